"""Lifting-wavelet kernels: Butterfly prediction, lifting update, analysis, synthesis, retargeting.

Every kernel is defined here, at import, with fixed types, so Warp builds this one module once per
device and caches it (no per-call or per-instance code generation). Kernel code imports only ``warp``.

Conventions
-----------
Positions and coefficients are ``wp.array2d(dtype=wp.vec3)`` of shape ``(F, V)``: row ``f`` is frame
``f`` (frames-major), column ``i`` is vertex ``i`` of the finest level. A thread reads and writes 12
contiguous bytes, and neighbouring threads touch neighbouring vertices of the same frame (coalesced).
Level ``j + 1`` is ``[old (V_j); new (n_j)]``, so level ``j`` is the prefix ``[0, V_j)`` of every
array and the new vertices of level ``j`` are the columns ``[V_j, V_j + n_j)``; after analysis the
same buffer holds the coefficients in place: coarse at ``[0, V_0)``, level-``j`` details at
``[V_j, V_{j+1})``.

Tables (built once on the host, read-only, shared by all frames), passed as ``wp.struct`` arguments
so that a launch names one table instead of matching a dozen positional arrays:

- :class:`Csr`: one sparse matrix by rows, CSR (``slice`` 0: ``ptr`` (rows + 1,) int32) or sliced ELL
  (``slice`` 32, the CUDA default: a warp's 32 rows side by side, ``ptr`` the slices' offsets), ``idx``
  int32 column indices, ``w`` float32 weights; :func:`row_span` reads a row in either.
- :class:`Level`: the tables of level ``j``: ``p`` the prediction ``N^j`` (n_j x V_j; row ``k`` is the
  stencil of new vertex ``V_j + k``, indices are old vertices in ``[0, V_j)``), ``u`` the update
  ``alpha^j`` (V_j x n_j; row ``i`` lists the new vertices that update old vertex ``i``, as *local*
  indices in ``[0, n_j)``: the vertex is ``V_j + idx``), and ``v_old = V_j``. The update is stored as
  the transpose of the per-new-vertex update stencil, so it is a gather, needs no atomics and is
  deterministic.
- :class:`RetargetTables`: what the retarget adds to the plain transform: ``source_neutral`` (V,) vec3
  (subtracted where a launch's ``has_neutral`` is set), ``maps`` (V,) mat33, the per-coefficient 3x3
  retargeting maps ``M_i`` (coarse and detail coefficients, finest-level vertex order),
  ``map_details`` (0: the detail maps are the identity, the paper's "global" details, and are never
  read), ``target_neutral`` (V,) vec3 (added where ``add_target`` is set) and ``target_residual`` (V,)
  vec3 (added where ``add_residual`` is set). The plain transform passes one-element stand-ins with
  every flag off (they are never read).

Launches are 2-D, ``dim=(ceil(F / 4), count)``: one launch per stage per level for a whole batch of
frames. Thread ``(b, k)`` handles vertex ``k`` of the frame block ``4b .. 4b + 3``
(:data:`FRAMES_PER_THREAD`): it reads each CSR entry (index, weight, map) once and applies it to the
four frames, whose accumulators (rows of a 4x3 matrix) are independent, so the loop is not one
serial chain of dependent adds; on the cpu device that measured 3x faster per stencil entry than one
frame per thread. The CSR row itself is read four entries at a time (:func:`entries4`; past the
row's end the index is clamped and the weight is an exact 0), so a thread has up to 16 independent
gathers in flight. Measured on an H100 (``bench/RESULTS.md``, the two committed runs: paper-scale
face, 5,214 vertices, 3 levels, Lounsbery lifting, 100k device-resident frames): one entry at a time
105 ms per batch and 157 us per one-frame preview, four at a time 79.5 ms and 111 us. In a partial
last block (``nb < 4`` real frames, e.g. a single preview frame) the missing rows are skipped by a
uniform branch; their frame indices are clamped to the last frame so no index is ever out of range.

Fusion (why each one removes a full pass over memory)
-----------------------------------------------------
1. ``S - S0`` is fused into the finest analysis level: :func:`analysis_predict` and
   :func:`analysis_update` read the source frame and the source neutral and subtract per element
   before any weight is applied (``has_neutral``), so every intermediate stays at displacement scale
   (float32 precision) and no separate subtraction pass writes ``D``. The finest level reads the
   input and writes the work buffer, which can be the output itself: the whole pipeline then runs
   in place in the output array and needs no work buffer.
2. Coarse map and first synthesis step: :func:`analysis_update_map_synthesis` is the level-0
   analysis update, the coarse map ``c'_i = M_i c_i`` and the level-0 synthesis update in one thread
   per base vertex. Analysis and synthesis updates read the same alpha row and the same details, so
   one read serves both and the mapped coarse coefficients are never stored.
3. Detail maps are applied where the details are consumed (synthesis update and prediction), never
   stored: there is no separate "map" pass over the detail coefficients.
4. ``+ T0`` is fused into the finest synthesis level: :func:`synthesis_update` adds ``T0`` to the old
   vertices as it writes them, and :func:`synthesis_predict` gathers those absolute positions and
   adds the precomputed target residual ``r_k = T0[V+k] - (N T0[:V])_k`` (float64 on the host), so
   ``T = N (T0 + E)_old + r + d = T0 + E`` for new vertices without re-reading ``E`` or ``T0``.
Prediction and update of one level cannot fuse: the update of old vertex ``i`` needs the details of
several new vertices, which other threads compute, so it would need a grid-wide barrier.
"""
import warp as wp

# Forward only: nothing differentiates through these kernels, and skipping the adjoint code halves the
# one-time compile of this module.
wp.set_module_options({"enable_backward": False})

__all__ = [
    "FRAMES_PER_THREAD", "Csr", "Level", "RetargetTables", "analysis_predict", "analysis_update",
    "analysis_update_map_synthesis", "synthesis_update", "synthesis_predict", "subdivide_predict", "copy_columns",
    "cast_vec3d",
]

FRAMES_PER_THREAD = 4
FB = wp.constant(FRAMES_PER_THREAD)
# Row r: the vec3 of frame r of a thread's frame block.
Block = wp.types.matrix(shape=(FRAMES_PER_THREAD, 3), dtype=wp.float32)


@wp.struct
class Csr:
    """One sparse matrix by rows: ``idx`` int32, ``w`` float32 and ``ptr`` int32, in one of two layouts.

    ``slice == 0``: CSR, ``ptr`` (rows + 1,), row ``k``'s entries ``ptr[k] .. ptr[k+1] - 1``.
    ``slice == S > 0``: sliced ELL, ``ptr`` (slices + 1,): slice ``s`` (rows ``S s .. S s + S - 1``)
    holds ``(ptr[s+1] - ptr[s]) / S`` entries per row, entry ``e`` of row ``k`` at
    ``ptr[s] + e S + k % S`` (rows shorter than their slice padded with weight 0), so the 32 threads of
    a warp, which take 32 consecutive rows, read one entry of all their rows from one line (S = 32)."""
    ptr: wp.array(dtype=wp.int32)
    idx: wp.array(dtype=wp.int32)
    w: wp.array(dtype=wp.float32)
    slice: int


@wp.struct
class Level:
    """Tables of level j: prediction ``p`` = N^j (n_j x V_j), update ``u`` = alpha^j (V_j x n_j), V_j."""
    p: Csr
    u: Csr
    v_old: int


@wp.struct
class RetargetTables:
    """Neutrals and coefficient maps of the retarget (stand-ins for the plain transform)."""
    source_neutral: wp.array(dtype=wp.vec3)
    maps: wp.array(dtype=wp.mat33)
    map_details: int
    target_neutral: wp.array(dtype=wp.vec3)
    target_residual: wp.array(dtype=wp.vec3)


@wp.func
def block_frames(block: int, frames: int):
    """Frame indices of frame block ``block``: 4b .. 4b + 3, clamped to the last frame ``frames - 1``."""
    last = frames - 1
    f = block * FB
    return wp.vec4i(f, wp.min(f + 1, last), wp.min(f + 2, last), wp.min(f + 3, last))


@wp.func
def row_span(t: Csr, k: int):
    """(first entry, end, stride) of row ``k`` of ``t`` in either layout (see :class:`Csr`)."""
    if t.slice == 0:
        return t.ptr[k], t.ptr[k + 1], 1
    s = k // t.slice
    start = t.ptr[s]
    first = start + k % t.slice
    return first, first + (t.ptr[s + 1] - start), t.slice


@wp.func
def entries4(t: Csr, e: int, end: int, stride: int):
    """Entries e, e + stride, e + 2 stride, e + 3 stride of a row of ``t`` ending at ``end``: (index,
    weight) x 4; past the end the index is clamped to the row's last entry and the weight is 0 (adds an
    exact zero)."""
    last = end - stride
    b = wp.min(e + stride, last)
    c = wp.min(e + 2 * stride, last)
    d = wp.min(e + 3 * stride, last)
    return (t.idx[e], t.w[e], t.idx[b], wp.where(e + stride < end, t.w[b], 0.0), t.idx[c],
            wp.where(e + 2 * stride < end, t.w[c], 0.0), t.idx[d], wp.where(e + 3 * stride < end, t.w[d], 0.0))


@wp.func
def load_block(x: wp.array2d(dtype=wp.vec3), fr: wp.vec4i, i: int):
    b = Block()
    for r in range(FB):
        b[r] = x[fr[r], i]
    return b


@wp.func
def store_block(x: wp.array2d(dtype=wp.vec3), fr: wp.vec4i, nb: int, i: int, b: Block):
    """Store the first ``nb`` rows of ``b`` (the block's real frames) at vertex ``i``."""
    for r in range(FB):
        if r < nb:
            x[fr[r], i] = b[r]


@wp.kernel
def analysis_predict(src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), lv: Level,
                     rt: RetargetTables, has_neutral: int):
    """Details of level j: ``dst[f, V+k] = x[f, V+k] - sum_e w_e x[f, idx_e]`` over row ``k`` of ``lv.p``
    with ``x = src - rt.source_neutral`` (``has_neutral``) or ``x = src``. dim = (F/4, n_j);
    ``V = lv.v_old``. ``src`` may be ``dst`` (reads only old vertices of other threads, writes only its
    own new one)."""
    block, k = wp.tid()
    v_old = lv.v_old
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    i = v_old + k
    d = load_block(src, fr, i)
    n = wp.vec3(0.0)
    if has_neutral != 0:
        n = rt.source_neutral[i]
    for r in range(FB):
        if r < nb:
            d[r] = d[r] - n
    e, end, step = row_span(lv.p, k)
    while e < end:
        ja, wa, jb, wb, jc, wc, jd, wd = entries4(lv.p, e, end, step)
        na = wp.vec3(0.0)
        nb_ = wp.vec3(0.0)
        nc = wp.vec3(0.0)
        nd = wp.vec3(0.0)
        if has_neutral != 0:
            na = rt.source_neutral[ja]
            nb_ = rt.source_neutral[jb]
            nc = rt.source_neutral[jc]
            nd = rt.source_neutral[jd]
        for r in range(FB):
            if r < nb:
                f = fr[r]
                d[r] = d[r] - wa * (src[f, ja] - na) - wb * (src[f, jb] - nb_) - wc * (src[f, jc] - nc) \
                    - wd * (src[f, jd] - nd)
        e = e + 4 * step
    store_block(dst, fr, nb, i, d)


@wp.kernel
def analysis_update(src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), lv: Level,
                    rt: RetargetTables, has_neutral: int):
    """Coarse positions of level j: ``dst[f, i] = x[f, i] + sum_e w_e dst[f, V + idx_e]`` over row ``i``
    of ``lv.u`` (details already in ``dst``), ``x`` as in :func:`analysis_predict`. dim = (F/4, V_j)."""
    block, i = wp.tid()
    v_old = lv.v_old
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    c = load_block(src, fr, i)
    if has_neutral != 0:
        n = rt.source_neutral[i]
        for r in range(FB):
            if r < nb:
                c[r] = c[r] - n
    e, end, step = row_span(lv.u, i)
    while e < end:
        ja, wa, jb, wb, jc, wc, jd, wd = entries4(lv.u, e, end, step)
        for r in range(FB):
            if r < nb:
                f = fr[r]
                c[r] = c[r] + wa * dst[f, v_old + ja] + wb * dst[f, v_old + jb] + wc * dst[f, v_old + jc] \
                    + wd * dst[f, v_old + jd]
        e = e + 4 * step
    store_block(dst, fr, nb, i, c)


@wp.kernel
def analysis_update_map_synthesis(src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), lv: Level,
                                  rt: RetargetTables, has_neutral: int, add_target: int):
    """Level 0 of the retarget: analysis update, coarse map and synthesis update of one base vertex.

    ``c = x[f, i] + sum_e w_e d_e``; ``dst[f, i] = M_i c - sum_e w_e M_(V+k_e) d_e (+ T0[i])`` over row
    ``i`` of ``lv.u``, with ``d_e = dst[f, V + idx_e]`` the (unmapped) level-0 details, ``M`` =
    ``rt.maps``, ``T0`` = ``rt.target_neutral``. dim = (F/4, V_0)."""
    block, i = wp.tid()
    v_old = lv.v_old
    maps = rt.maps
    map_details = rt.map_details
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    c = load_block(src, fr, i)
    if has_neutral != 0:
        n = rt.source_neutral[i]
        for r in range(FB):
            if r < nb:
                c[r] = c[r] - n
    back = Block()
    e, end, step = row_span(lv.u, i)
    while e < end:
        ja, wa, jb, wb, jc, wc, jd, wd = entries4(lv.u, e, end, step)
        ma = v_old + ja
        mb = v_old + jb
        mc = v_old + jc
        md = v_old + jd
        xa = wp.identity(n=3, dtype=wp.float32)
        xb = xa
        xc = xa
        xd = xa
        if map_details != 0:
            xa = maps[ma]
            xb = maps[mb]
            xc = maps[mc]
            xd = maps[md]
        for r in range(FB):
            if r < nb:
                f = fr[r]
                da = dst[f, ma]
                db = dst[f, mb]
                dc = dst[f, mc]
                dd = dst[f, md]
                c[r] = c[r] + wa * da + wb * db + wc * dc + wd * dd
                if map_details != 0:
                    da = xa * da
                    db = xb * db
                    dc = xc * dc
                    dd = xd * dd
                back[r] = back[r] + wa * da + wb * db + wc * dc + wd * dd
        e = e + 4 * step
    mi = maps[i]
    t = wp.vec3(0.0)
    if add_target != 0:
        t = rt.target_neutral[i]
    for r in range(FB):
        if r < nb:
            c[r] = mi * c[r] - back[r] + t
    store_block(dst, fr, nb, i, c)


@wp.kernel
def synthesis_update(old_src: wp.array2d(dtype=wp.vec3), coef: wp.array2d(dtype=wp.vec3),
                     dst: wp.array2d(dtype=wp.vec3), lv: Level, rt: RetargetTables, add_target: int):
    """Undo the update of level j: ``dst[f, i] = old_src[f, i] - sum_e w_e M d_e (+ T0[i])`` over row
    ``i`` of ``lv.u``, ``d_e = coef[f, V + idx_e]`` mapped by its coefficient map if
    ``rt.map_details``, ``T0`` = ``rt.target_neutral``. dim = (F/4, V_j). Any of the three arrays may
    alias (each thread writes only its own old vertex)."""
    block, i = wp.tid()
    v_old = lv.v_old
    maps = rt.maps
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    c = load_block(old_src, fr, i)
    e, end, step = row_span(lv.u, i)
    while e < end:
        ja, wa, jb, wb, jc, wc, jd, wd = entries4(lv.u, e, end, step)
        ma = v_old + ja
        mb = v_old + jb
        mc = v_old + jc
        md = v_old + jd
        if rt.map_details == 0:
            for r in range(FB):
                if r < nb:
                    f = fr[r]
                    c[r] = c[r] - wa * coef[f, ma] - wb * coef[f, mb] - wc * coef[f, mc] - wd * coef[f, md]
        else:
            xa = maps[ma]
            xb = maps[mb]
            xc = maps[mc]
            xd = maps[md]
            for r in range(FB):
                if r < nb:
                    f = fr[r]
                    c[r] = c[r] - wa * (xa * coef[f, ma]) - wb * (xb * coef[f, mb]) - wc * (xc * coef[f, mc]) \
                        - wd * (xd * coef[f, md])
        e = e + 4 * step
    if add_target != 0:
        t = rt.target_neutral[i]
        for r in range(FB):
            if r < nb:
                c[r] = c[r] + t
    store_block(dst, fr, nb, i, c)


@wp.kernel
def synthesis_predict(coef: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), lv: Level,
                      rt: RetargetTables, add_residual: int):
    """New vertices of level j+1: ``dst[f, V+k] = sum_e w_e dst[f, idx_e] + M d (+ r[V+k])`` over row
    ``k`` of ``lv.p``, with ``d = coef[f, V+k]``, ``M`` mapped if ``rt.map_details``, ``r`` =
    ``rt.target_residual``. dim = (F/4, n_j). ``coef`` may be ``dst`` (same element, same thread)."""
    block, k = wp.tid()
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    i = lv.v_old + k
    x = load_block(coef, fr, i)
    if rt.map_details != 0:
        mi = rt.maps[i]
        for r in range(FB):
            if r < nb:
                x[r] = mi * x[r]
    if add_residual != 0:
        t = rt.target_residual[i]
        for r in range(FB):
            if r < nb:
                x[r] = x[r] + t
    e, end, step = row_span(lv.p, k)
    while e < end:
        ja, wa, jb, wb, jc, wc, jd, wd = entries4(lv.p, e, end, step)
        for r in range(FB):
            if r < nb:
                f = fr[r]
                x[r] = x[r] + wa * dst[f, ja] + wb * dst[f, jb] + wc * dst[f, jc] + wd * dst[f, jd]
        e = e + 4 * step
    store_block(dst, fr, nb, i, x)


@wp.kernel
def subdivide_predict(dst: wp.array2d(dtype=wp.vec3), lv: Level):
    """Butterfly subdivision step (synthesis with zero details): ``dst[f, V+k] = (N dst[f, :V])_k`` with
    ``N = lv.p``, ``V = lv.v_old``. dim = (F/4, n_j)."""
    block, k = wp.tid()
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    x = Block()
    e, end, step = row_span(lv.p, k)
    while e < end:
        ja, wa, jb, wb, jc, wc, jd, wd = entries4(lv.p, e, end, step)
        for r in range(FB):
            if r < nb:
                f = fr[r]
                x[r] = x[r] + wa * dst[f, ja] + wb * dst[f, jb] + wc * dst[f, jc] + wd * dst[f, jd]
        e = e + 4 * step
    store_block(dst, fr, nb, lv.v_old + k, x)


@wp.kernel
def copy_columns(src: wp.array2d(dtype=wp.vec3), src_col: int, dst: wp.array2d(dtype=wp.vec3), dst_col: int):
    """``dst[f, dst_col + i] = src[f, src_col + i]``; dim = (F/4, count). Splits and joins coefficient
    blocks (coarse, details of one level) on the device."""
    block, i = wp.tid()
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    store_block(dst, fr, nb, dst_col + i, load_block(src, fr, src_col + i))


@wp.kernel
def cast_vec3d(src: wp.array2d(dtype=wp.vec3d), dst: wp.array2d(dtype=wp.vec3)):
    """float64 -> float32 positions on the device; dim = (F/4, V)."""
    block, i = wp.tid()
    fr = block_frames(block, dst.shape[0])
    nb = wp.min(FB, dst.shape[0] - block * FB)    # real frames in this block
    for r in range(FB):
        if r < nb:
            dst[fr[r], i] = wp.vec3(src[fr[r], i])
