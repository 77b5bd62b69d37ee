"""Run a script on Warp's cpu device with real lanes and barriers (``wp.config.enable_cpu_blocks``), in a
subprocess so that the setting does not change the test process's kernels: how the CUDA forms of the
tiled kernels (shared tiles, block barriers, native snippets) are tested on a machine without a GPU.

The script gets :data:`PRELUDE` first: ``d`` the case (``N``, ``A`` the lifting operators as canonical
CSR, ``sizes`` and the named arrays), ``vec(x)`` an (n,) vec3 cpu array of x; it saves its results with
``np.savez(sys.argv[2], ...)``."""
import subprocess
import sys

import numpy as np
import scipy.sparse as sp

PRELUDE = r"""
import sys
import numpy as np
import warp as wp
wp.config.enable_cpu_blocks = True          # Warp's cpu device then runs block_dim lanes with barriers
wp.config.quiet = True
wp.init()
d = np.load(sys.argv[1], allow_pickle=True)
N, A, sizes = list(d["N"]), list(d["A"]), [int(s) for s in d["sizes"]]
vec = lambda x: wp.array(np.asarray(x, np.float32), dtype=wp.vec3, device="cpu")
"""


def run_with_lanes(script: str, tmp_path, N, A, sizes, **arrays):
    """:data:`PRELUDE` + ``script`` on the case (N, A, sizes, arrays) in a subprocess; its saved results
    (an NpzFile)."""
    canon = [sp.csr_matrix(m, dtype=np.float64) for m in N], [sp.csr_matrix(m, dtype=np.float64) for m in A]
    for m in canon[0] + canon[1]:
        m.sum_duplicates(), m.sort_indices()
    case, out = tmp_path / "case.npz", tmp_path / "out.npz"
    np.savez(case, N=np.array(canon[0], dtype=object), A=np.array(canon[1], dtype=object), sizes=np.array(sizes),
             **arrays)
    subprocess.run([sys.executable, "-c", PRELUDE + script, str(case), str(out)], check=True, timeout=600)
    return np.load(out)
