"""Host tables (checked float64 CSR operators) and their device form, uploaded once per object.

Device form (:mod:`warpwave.kernels.lifting`): one :class:`~warpwave.kernels.lifting.Level` struct
per level (prediction and update rows, sliced ELL by default, V_j) and one
:class:`~warpwave.kernels.lifting.RetargetTables` (neutrals, coefficient maps, target residual; the
plain transform gets one-element stand-ins that no launch reads). The fused kernel's tables are in
:mod:`.fused`.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import warp as wp

from ..kernels import lifting as K


def csr(mat, shape: tuple[int, int], name: str) -> sp.csr_matrix:
    """Canonical CSR float64 copy of ``mat`` (sparse or dense) with the expected shape."""
    if mat is None:
        return sp.csr_matrix(shape, dtype=np.float64)
    m = sp.csr_matrix(mat, dtype=np.float64, copy=True)
    if m.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {m.shape}")
    m.sum_duplicates()
    m.eliminate_zeros()
    m.sort_indices()
    if not np.all(np.isfinite(m.data)):
        raise ValueError(f"{name} has non-finite weights")
    return m


def level_sizes(prediction) -> list[int]:
    """[V_0, ..., V_n] from the shapes of the prediction blocks N^j (n_j, V_j)."""
    if not isinstance(prediction, (list, tuple)) or len(prediction) == 0:
        raise ValueError("prediction must be a non-empty list of (n_j, V_j) matrices, one per level")
    sizes = [int(prediction[0].shape[1])]
    for j, N in enumerate(prediction):
        if len(N.shape) != 2 or N.shape[1] != sizes[-1]:
            raise ValueError(f"prediction[{j}] must have shape (n_{j}, {sizes[-1]}), got {tuple(N.shape)}")
        sizes.append(sizes[-1] + int(N.shape[0]))
    return sizes


def operators(prediction, update) -> tuple[list[int], list[sp.csr_matrix], list[sp.csr_matrix]]:
    """(sizes [V_0..V_n], canonical N^j (n_j, V_j), canonical alpha^j (V_j, n_j)) from the caller's
    lists; ``update`` None: all lazy. ValueError naming the first bad block."""
    sizes = level_sizes(prediction)
    n = len(sizes) - 1
    if update is None:
        update = [None] * n
    if not isinstance(update, (list, tuple)) or len(update) != n:
        got = len(update) if isinstance(update, (list, tuple)) else type(update).__name__
        raise ValueError(f"update must be a list of {n} matrices (one per level), got {got}")
    pred = [csr(N, (sizes[j + 1] - sizes[j], sizes[j]), f"prediction[{j}]") for j, N in enumerate(prediction)]
    upd = [csr(a, (sizes[j], sizes[j + 1] - sizes[j]), f"update[{j}]") for j, a in enumerate(update)]
    return sizes, pred, upd


def upload_csr(m: sp.csr_matrix, device) -> tuple:
    """(indptr int32, indices int32, weights float32) on ``device``; empty index arrays padded to one
    element so that every array has storage."""
    idx = m.indices.astype(np.int32) if m.nnz else np.zeros(1, np.int32)
    w = m.data.astype(np.float32) if m.nnz else np.zeros(1, np.float32)
    return (wp.array(m.indptr.astype(np.int32), dtype=wp.int32, device=device),
            wp.array(idx, dtype=wp.int32, device=device),
            wp.array(w, dtype=wp.float32, device=device))


# Shared memory has 32 banks of 4-byte words. The fused kernel's tile holds one (FPB, 3) float32 block
# per vertex, 9 words at its default of 3 frames (3 at one frame): word c of vertex v lies in bank
# (9 v + c) mod 32, so the 32 lanes of a warp reading entry e of their rows wait for as many rounds as
# the most distinct vertices whose indices agree mod 32 (one vertex read by several lanes is one
# broadcast). Entries in CSR order measured 2.3 rounds per read on an H200 (Nsight Compute: 57% of the
# shared wavefronts were conflicts); ordered by :func:`spread_banks` they come close to one.
BANKS = 32
# Entries the fused kernel's gathers issue at once (kernels/fused.py: ``gather`` and the C++
# ``_TILE_GATHER``, which steps by four and clamps none): its sliced-ELL tables come in widths of this
# many, and the model counts the reads it makes.
GATHERS_IN_FLIGHT = 4


def bank_period(frames_per_block: int) -> int:
    """The index period of the fused tile's bank conflicts: two vertices' blocks of ``3 FPB`` words
    share banks word for word where their indices agree mod ``32 / gcd(3 FPB, 32)`` (32 at 1 or 3
    frames, 16 at 2, 8 at 4, 4 at 8)."""
    return BANKS // int(np.gcd(3 * int(frames_per_block), BANKS))


def spread_banks(idx: np.ndarray, w: np.ndarray, lens: np.ndarray, widths: np.ndarray,
                 banks: int = BANKS) -> tuple[np.ndarray, ...]:
    """The entries of each slice's rows reordered so that one entry position of a slice reads distinct
    shared-memory banks: ``banks`` residues ``vertex % banks``.

    idx, w : (S, R, W) int64 / float64, slice ``s``'s row ``r``'s entries; entries ``>= lens[s, r]``
        are unused (any value).
    lens : (S, R) int, each row's entries (at most W).
    widths : (S,) int, the positions slice ``s`` has (``lens[s] <= widths[s] <= W``); its positions
        from ``widths[s]`` on stay weight 0.

    Returns ``(idx, w)`` of shape (S, W, R): position ``e`` of row ``r`` (sliced ELL's order). Each row
    keeps its own entries, in another order, and fills its other positions with weight 0 and an index
    another lane of that position reads (a broadcast, not one more bank round).

    Greedy, one position at a time, every slice at once: each residue takes the vertex that the most
    rows still hold (rows that must place an entry now count first), each row takes that vertex of a
    residue where it holds one; a row that must place one and holds none of them takes the entry whose
    residue has the fewest vertices so far."""
    S, R, W = idx.shape
    live = np.arange(W)[None, None, :] < lens[:, :, None]                 # (S, R, W) entries not yet placed
    out_i = np.zeros((S, W, R), np.int64)
    out_w = np.zeros((S, W, R), np.float64)
    res = idx % banks
    # each (slice, vertex) once: its id, its (slice, residue) group
    key = np.arange(S)[:, None, None] * (int(idx.max()) + 1) + idx
    uniq, uid = np.unique(np.where(live, key, -1), return_inverse=True)
    uid = uid.reshape(idx.shape)
    nu = len(uniq)
    group = (np.arange(S)[:, None, None] * banks + res)
    group_of = np.zeros(nu, np.int64)
    group_of[uid[live]] = group[live]
    ids = np.arange(nu)
    for e in range(W):
        left = widths[:, None] - e
        held = live.sum(2)
        forced = (held > 0) & (held >= left)                               # (S, R): must place one now
        weight = np.broadcast_to(np.where(forced, R * W + 1, 1)[:, :, None], idx.shape)
        has = np.zeros((S, R), bool)
        col = np.zeros((S, R), np.int64)
        taken = np.zeros(S * banks, bool)                                  # residues read at this position
        for _ in range(4):              # rounds: residues whose best vertex no open row took choose again
            open_ = live & ~has[:, :, None] & ~taken[group]
            if not open_.any():
                break
            # per (slice, residue) the vertex the most open rows hold (forced rows first)
            total = np.bincount(uid[open_], weights=weight[open_], minlength=nu)
            top = np.zeros(S * banks)
            np.maximum.at(top, group_of, total)
            cand = (total > 0) & (total == top[group_of])
            best = np.full(S * banks, nu, np.int64)
            np.minimum.at(best, group_of[cand], ids[cand])
            hit = open_ & (uid == best[group])
            new = hit.any(2)
            if not new.any():
                break
            # a row holding several chosen vertices takes the most held one, so that few are left unread
            col = np.where(new, np.argmax(np.where(hit, total[uid], -1.0), 2), col)
            has |= new
            si, ri = np.nonzero(new)
            taken[group[si, ri, col[si, ri]]] = True
        need = forced & ~has
        if need.any():                  # rare: a vertex already read at this position, else the emptiest residue
            read = [dict() for _ in range(S)]                              # residue -> vertices read
            for s_, r_ in zip(*np.nonzero(has)):
                v = int(idx[s_, r_, col[s_, r_]])
                read[s_].setdefault(v % banks, set()).add(v)
            for s_, r_ in zip(*np.nonzero(need)):
                cand = np.nonzero(live[s_, r_])[0]
                cost = [0 if int(idx[s_, r_, c]) in read[s_].get(int(res[s_, r_, c]), ()) else
                        len(read[s_].get(int(res[s_, r_, c]), ())) + 1 for c in cand]
                c = cand[int(np.argmin(cost))]
                read[s_].setdefault(int(res[s_, r_, c]), set()).add(int(idx[s_, r_, c]))
                col[s_, r_] = c
                has[s_, r_] = True
        si, ri = np.nonzero(has)
        ci = col[si, ri]
        out_i[si, e, ri] = idx[si, ri, ci]
        out_w[si, e, ri] = w[si, ri, ci]
        live[si, ri, ci] = False
        # the other rows read the vertex of the slice's first placing row (weight 0: a broadcast of a
        # read already made), or of its first entry where no row places one
        first_row = np.argmax(has, 1)
        pad = np.where(has.any(1), out_i[np.arange(S), e, first_row], idx[:, 0, 0])
        si, ri = np.nonzero(~has)
        out_i[si, e, ri] = pad[si]
    return out_i, out_w


def gather_rounds(lvl: np.ndarray, off: np.ndarray, idx: np.ndarray, rows, slice_rows: int = 32,
                  banks: int = BANKS, group: int = GATHERS_IN_FLIGHT) -> float:
    """Shared-memory rounds per warp read of sliced-ELL tables, as the fused kernel reads them: the mean
    over every slice and every entry position it reads (in ``group``s, the last entry repeated) of the
    most distinct vertices among the slice's real rows whose indices agree mod ``banks`` (1: no bank
    conflict). A model of the hardware's bank conflicts, not a measurement.

    lvl, off, idx : :func:`sliced_ell`'s first three arrays; rows : each level's row count."""
    total, reads = 0, 0
    for j, n in enumerate(rows):
        for s in range(-(-int(n) // slice_rows)):
            a, b = int(off[lvl[j] + s]), int(off[lvl[j] + s + 1])
            width = (b - a) // slice_rows
            if width == 0:
                continue
            block = idx[a:b].reshape(width, slice_rows)[:, :min(slice_rows, int(n) - s * slice_rows)]
            for e in range(-(-width // group) * group):
                v = np.unique(block[min(e, width - 1)])
                total += int(np.bincount(v % banks, minlength=banks).max())
                reads += 1
    return total / max(reads, 1)


_SLICE_BATCH = 256          # slices laid out at once by sliced_ell (its scratch: 256 x 32 x width entries)


def sliced_ell(mats: list[sp.csr_matrix], col_offsets, slice_rows: int = 32, banks: int = 0,
               group: int = 1) -> tuple[np.ndarray, ...]:
    """The CSR matrices ``mats`` (one per level) in sliced ELL: each level's rows in slices of
    ``slice_rows``; slice ``s`` holds ``width_s`` (its longest row, rounded up to a multiple of
    ``group``) entries per row, entry ``e`` of its row ``r`` at ``off[s] + e * slice_rows + r``, so the
    rows of one warp read entry ``e`` from one line. A row shorter than its slice is padded with weight
    0 (an exact zero added to a value the row reads anyway; an empty row pads with index 0)::

        slice s, rows r0..r0+31 ->  off[s]: [row r0 e0, row r0+1 e0, ..., row r0+31 e0,
                                             row r0 e1, ...                          ] (width_s x 32)

    ``banks`` 0: each row's entries in CSR order, padded with its last index. ``banks`` 32 (the fused
    kernel, which gathers from shared memory): each slice's entries reordered by :func:`spread_banks`,
    so the lanes' reads of one entry fall in distinct banks where the rows allow it.

    Returns ``lvl`` (levels,) int32 (level j's first slice), ``off`` (slices + 1,) int32, ``idx`` int32
    column indices plus ``col_offsets[j]`` (global vertices), ``w`` float32."""
    lvl, offs, idx, w = [], [0], [], []
    for m, c0 in zip(mats, col_offsets):
        lvl.append(len(offs) - 1)
        n = m.shape[0]
        if n == 0:
            continue
        lens = np.diff(m.indptr)
        slices = -(-n // slice_rows)
        row_lens = np.zeros(slices * slice_rows, np.int64)
        row_lens[:n] = lens
        row_lens = row_lens.reshape(slices, slice_rows)
        widths = -(-row_lens.max(1) // group) * group                      # (slices,)
        for s0 in range(0, slices, _SLICE_BATCH):                         # bounded scratch per batch
            s1 = min(slices, s0 + _SLICE_BATCH)
            rl, wd = row_lens[s0:s1], widths[s0:s1]
            width = int(wd.max())
            rows = np.arange(s0 * slice_rows, s1 * slice_rows).reshape(s1 - s0, slice_rows)
            start = m.indptr[np.minimum(rows, n)]                        # (batch, R)
            e = np.arange(width)[None, None, :]
            src = np.minimum(start[:, :, None] + np.minimum(e, np.maximum(rl - 1, 0)[:, :, None]), max(m.nnz - 1, 0))
            bi = np.where(rl[:, :, None] > 0, m.indices[src] + c0, 0) if m.nnz else np.zeros(src.shape, np.int64)
            bw = np.where(e < rl[:, :, None], m.data[src], 0.0) if m.nnz else np.zeros(src.shape)
            if banks and width:
                bi, bw = spread_banks(bi.astype(np.int64), bw, rl, wd, banks)   # (batch, width, R)
            else:
                bi, bw = bi.transpose(0, 2, 1), bw.transpose(0, 2, 1)
            for k in range(s1 - s0):
                idx.append(bi[k, :wd[k]].ravel())
                w.append(bw[k, :wd[k]].ravel())
                offs.append(offs[-1] + int(wd[k]) * slice_rows)
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts and sum(map(len, parts)) else np.zeros(1, dt)  # noqa: E731
    return (np.asarray(lvl, np.int32), np.asarray(offs, np.int32), cat(idx, np.int32), cat(w, np.float32))


# Rows per slice of the multi-launch kernels' tables (:class:`~warpwave.kernels.lifting.Csr`) per device
# kind. CUDA: 32, a warp's consecutive rows, so that a warp reads one entry of its 32 rows from one
# line. cpu: 0, plain CSR (one thread walks its row; sliced ELL measured 1.4x slower there, 15.7 against
# 11.2 ms for 64 paper-scale frames, bit-identical results). Setting "cuda" to 0 restores the CSR
# tables of before 2026-12-21 (bench/fused.py times both on one card).
ROW_SLICE = {"cpu": 0, "cuda": 32}


def csr_struct(m: sp.csr_matrix, device, slice_rows: int | None = None) -> K.Csr:
    """``m`` as a :class:`~warpwave.kernels.lifting.Csr` struct: sliced ELL of ``slice_rows`` rows
    (default :data:`ROW_SLICE` for the device's kind) or, with 0, plain CSR (:func:`upload_csr`)."""
    if slice_rows is None:
        slice_rows = ROW_SLICE["cpu" if wp.get_device(device).is_cpu else "cuda"]
    slice_rows = int(slice_rows)
    t = K.Csr()
    t.slice = slice_rows
    if slice_rows == 0:
        t.ptr, t.idx, t.w = upload_csr(m, device)
    else:
        _, off, idx, w = sliced_ell([m], [0], slice_rows)
        t.ptr = wp.array(off, dtype=wp.int32, device=device)
        t.idx = wp.array(idx, dtype=wp.int32, device=device)
        t.w = wp.array(w, dtype=wp.float32, device=device)
    return t


class LevelTables:
    """Device tables of one level j: ``table`` (a :class:`~warpwave.kernels.lifting.Level`: prediction
    rows per new vertex, update rows per old vertex, V_j), its ``p`` and ``u`` CSR structs, ``v_old``
    = V_j, ``n_new`` = n_j and ``lazy`` (no update weights)."""

    def __init__(self, N: sp.csr_matrix, alpha: sp.csr_matrix, v_old: int, device):
        self.v_old = v_old
        self.n_new = N.shape[0]
        self.lazy = alpha.nnz == 0
        self.p = csr_struct(N, device)
        self.u = csr_struct(alpha, device)
        self.table = K.Level()
        self.table.p, self.table.u, self.table.v_old = self.p, self.u, int(v_old)


def vec3_table(x, n: int, name: str, device) -> wp.array:
    """(n, 3) finite float positions as an (n,) vec3 float32 array; ValueError naming shape or vertex."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} has non-finite values (vertex {int(np.argwhere(~np.isfinite(x))[0, 0])})")
    return wp.array(x.astype(np.float32), dtype=wp.vec3, device=device)


def retarget_tables(device, source_neutral: wp.array | None = None, maps: wp.array | None = None,
                    map_details: int = 0, target_neutral: wp.array | None = None,
                    target_residual: wp.array | None = None) -> K.RetargetTables:
    """A :class:`~warpwave.kernels.lifting.RetargetTables`; arrays left out are one-element zero
    stand-ins (a struct needs every field; the launches that get them have their flags off)."""
    no_vec3 = wp.zeros(1, dtype=wp.vec3, device=device)
    t = K.RetargetTables()
    t.source_neutral = no_vec3 if source_neutral is None else source_neutral
    t.maps = wp.zeros(1, dtype=wp.mat33, device=device) if maps is None else maps
    t.map_details = int(map_details)
    t.target_neutral = no_vec3 if target_neutral is None else target_neutral
    t.target_residual = no_vec3 if target_residual is None else target_residual
    return t
