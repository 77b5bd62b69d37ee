"""The remesher is deterministic, honest and bounded (issue 15).

- Float noise: the same face written to OBJ with 6 decimals (a change of up to 5e-7, ~1e-8 of the
  diagonal) or moved by a random 1e-7 of the diagonal gives the same base mesh, face for face.
- Honest: ``quality.ok`` with reasons; a remesh that is not ok warns (RemeshQualityWarning).
- Bounded: the base face count and the fine level's size are capped, with a ValueError before the
  memory is spent.
"""
import numpy as np
import pytest

from warpwave.data import ict_face
from warpwave.io.obj import read_obj
from warpwave.remesher import remesh


def _obj_6_decimals(path, v, f):
    """Write (v, f) as an OBJ with '%.6f' coordinates (what many exporters write) and read it back."""
    lines = ["v %.6f %.6f %.6f" % tuple(p) for p in v] + ["f %d %d %d" % tuple(t + 1) for t in f]
    path.write_text("\n".join(lines) + "\n")
    return read_obj(path)


def _same_base(a, b):
    np.testing.assert_array_equal(a.hierarchy.faces(0), b.hierarchy.faces(0))
    assert a.num_fine == b.num_fine
    assert a.quality.refinement_rounds == b.quality.refinement_rounds


@pytest.mark.parametrize("shape", ["generic_neutral_mesh", "identity001"])
def test_same_base_after_obj_round_trip_and_noise(shape, ict, ict_remesh3, tmp_path):
    f = ict["faces"]
    v = ict_face(shape)[0]
    ref = ict_remesh3 if shape == "generic_neutral_mesh" else remesh(v, f, levels=3)
    v6, f6 = _obj_6_decimals(tmp_path / "face.obj", v, f)
    np.testing.assert_array_equal(f6, f)
    assert 0 < np.abs(v6 - v).max() <= 5e-7 + 1e-12
    _same_base(remesh(v6, f6, levels=3), ref)
    if shape == "generic_neutral_mesh":
        diag = np.linalg.norm(v.max(0) - v.min(0))
        noisy = v + np.random.default_rng(7).uniform(-1e-7, 1e-7, v.shape) * diag
        _same_base(remesh(noisy, f, levels=3), ref)
    print(f"{shape}: base {ref.quality.base_faces} faces, fine {ref.num_fine} vertices, the same after "
          f"the 6-decimal round trip")


# ------------------------------------------------------------------------------------- OBJ NUL padding

def test_obj_trailing_nul_padding_is_read(tmp_path):
    """Exporters that pad files to a block size end them in NUL bytes: read as if they were not there."""
    from warpwave.io.errors import AnimationFileError
    from warpwave.io.obj import read_obj_positions

    text = b"v 0 0 0\nv 1 0 0\nv 0 1 0.5\nf 1 2 3\n"
    (tmp_path / "plain.obj").write_bytes(text)
    want = read_obj(tmp_path / "plain.obj")
    for name, data in {"padded": text + b"\0" * 509, "padded, no final line break": text[:-1] + b"\0" * 3}.items():
        p = tmp_path / "padded.obj"
        p.write_bytes(data)
        got = read_obj(p)
        np.testing.assert_array_equal(got[0], want[0], err_msg=name)
        np.testing.assert_array_equal(got[1], want[1], err_msg=name)
        np.testing.assert_array_equal(read_obj_positions(p), want[0], err_msg=name)
    # A NUL inside the text is still binary content, named by its byte offset.
    (tmp_path / "inner.obj").write_bytes(text[:8] + b"\0" + text[8:] + b"\0\0")
    with pytest.raises(AnimationFileError, match="NUL byte at byte 8"):
        read_obj(tmp_path / "inner.obj")
