"""Kernels between a face's own topology and the shared semi-regular one (docs/design.md §10, §11).

The public pipeline (:class:`warpwave.pipeline.FaceRetargeter`) runs, per frame ``f``::

    D      = X[f] - X0                    source displacement, own topology (V_s vertices)
    d      = S_s D                        sampled onto the fine semi-regular mesh (V_n)   sample_displacement
    r      = D - T_s d                    what the fine mesh cannot represent (residual)  residual
    e      = retarget(d)                  the wavelet retarget, at displacement scale    (kernels/lifting.py)
    Y[f]   = Y0 + (1 - w) (T_t e + M C r) + w K C D                                      compose_output

``S`` and ``T`` are the remesh's sparse barycentric maps, ``C`` the correspondence from each target
vertex to a point of the source's own surface (the identity for a target of the source's topology) and
``M`` a 3x3 map per target vertex (the identity for global details) and ``w`` the contact weight of
each target vertex (1 on the lid and lip contours, falling to 0 a band away: there the source
displacement is carried through ``K``, the hole's size ratio times the local frame change, so that
gaps the source closes close on the target too). Every sparse map is a CSR
table read as a gather (``ptr`` (rows + 1,) int32, ``idx`` int32, ``w`` float32), one thread per
(frame, row), so nothing needs atomics and the result is deterministic. ``compose_output`` adds the
residual where the output is written: the fine-to-original map, the residual carry, the contact blend
and ``+ Y0`` are one pass over the output. Everything between input and output stays at displacement scale, which is what
float32 needs (positions are ~10 cm, motions ~1 mm-1 cm).

Arrays are ``wp.array2d(dtype=wp.vec3)`` of shape (frames, vertices), as in kernels/lifting.py.
Kernel code imports only ``warp``.
"""
import warp as wp

wp.set_module_options({"enable_backward": False})

__all__ = ["sample_displacement", "residual", "compose_output"]


@wp.func
def gather(ptr: wp.array(dtype=wp.int32), idx: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32),
           x: wp.array2d(dtype=wp.vec3), f: int, i: int):
    """Row ``i`` of a CSR matrix times frame ``f`` of ``x``."""
    acc = wp.vec3(0.0)
    for e in range(ptr[i], ptr[i + 1]):
        acc = acc + w[e] * x[f, idx[e]]
    return acc


@wp.kernel
def sample_displacement(x: wp.array2d(dtype=wp.vec3), x0: wp.array(dtype=wp.vec3),
                        ptr: wp.array(dtype=wp.int32), idx: wp.array(dtype=wp.int32),
                        w: wp.array(dtype=wp.float32), out: wp.array2d(dtype=wp.vec3)):
    """``out[f, i] = sum_e w[e] (x[f, idx[e]] - x0[idx[e]])``: S (X - X0). dim = (F, rows of S)."""
    f, i = wp.tid()
    acc = wp.vec3(0.0)
    for e in range(ptr[i], ptr[i + 1]):
        k = idx[e]
        acc = acc + w[e] * (x[f, k] - x0[k])
    out[f, i] = acc


@wp.kernel
def residual(x: wp.array2d(dtype=wp.vec3), x0: wp.array(dtype=wp.vec3), ptr: wp.array(dtype=wp.int32),
             idx: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32), fine: wp.array2d(dtype=wp.vec3),
             out: wp.array2d(dtype=wp.vec3)):
    """``out[f, u] = (x[f, u] - x0[u]) - (T fine[f])[u]``: the residual level. dim = (F, V_s)."""
    f, u = wp.tid()
    out[f, u] = (x[f, u] - x0[u]) - gather(ptr, idx, w, fine, f, u)


@wp.kernel
def compose_output(y0: wp.array(dtype=wp.vec3), t_ptr: wp.array(dtype=wp.int32), t_idx: wp.array(dtype=wp.int32),
                   t_w: wp.array(dtype=wp.float32), fine: wp.array2d(dtype=wp.vec3),
                   c_ptr: wp.array(dtype=wp.int32), c_idx: wp.array(dtype=wp.int32),
                   c_w: wp.array(dtype=wp.float32), res: wp.array2d(dtype=wp.vec3), add_residual: int,
                   maps: wp.array(dtype=wp.mat33), x: wp.array2d(dtype=wp.vec3), x0: wp.array(dtype=wp.vec3),
                   contact: wp.array(dtype=wp.float32), contact_maps: wp.array(dtype=wp.mat33), add_contact: int,
                   out: wp.array2d(dtype=wp.vec3)):
    """``out[f, v] = y0[v] + (1 - w_v) ((T_t fine[f])[v] + M_v (C res[f])[v]) + w_v K_v (C (x[f] - x0))[v]``
    with ``w = contact`` (only if ``add_contact``; the residual term only if ``add_residual``).
    dim = (F, V_t)."""
    f, v = wp.tid()
    acc = gather(t_ptr, t_idx, t_w, fine, f, v)
    if add_residual != 0:
        acc = acc + maps[v] * gather(c_ptr, c_idx, c_w, res, f, v)
    if add_contact != 0:
        w = contact[v]
        if w > 0.0:
            d = wp.vec3(0.0)
            for e in range(c_ptr[v], c_ptr[v + 1]):
                k = c_idx[e]
                d = d + c_w[e] * (x[f, k] - x0[k])
            acc = (1.0 - w) * acc + w * (contact_maps[v] * d)
    out[f, v] = y0[v] + acc
