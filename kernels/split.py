"""The lifting updates of one frame with each row split over several lanes (CUDA preview).

At one frame the multi-launch kernels (:mod:`.lifting`) have one thread per row, and an update row is
long (25-28 entries on average at paper scale, up to 45): its thread walks it as a chain of dependent
loads (index, then value), four entries at a time, so the launch lasts as long as its longest chain
(measured on an H100 at F = 1: 13-14 us per update launch against 8.5 us per prediction launch,
bench/results/cuda-h100-2026-12-21-profile.json). Here ``LANES`` lanes share a row: lane ``l`` takes
entries ``l, l + LANES, ...`` (four at a time), the lanes' partial sums meet in a shared tile, and the
row's first lane adds them in lane order and writes the vertex::

    block of ROWS x LANES threads:  thread t -> row  b ROWS + t // LANES,  lane t % LANES
    partials (t)  --tile barrier-->  lane 0 of each row: s = p_0 + p_1 + ... + p_(LANES-1)

One kernel serves the three update stages (``mode``): 0 the analysis update
(``dst = x + sum w d``), 1 level 0 of the retarget (``dst = M_i (x + sum w d) - sum w M d (+ T0)``),
2 the synthesis update (``dst = old - sum w M d (+ T0)``), with ``x = src - S0`` where ``has_neutral``.
The sums run in another order than the one-thread-per-row kernels, so a frame agrees with them to
float32 rounding, not bit for bit. Frame 0 of the arrays only (a preview frame); CUDA form (launch
with ``wp.launch_tiled(update_split, dim=[ceil(rows / ROWS)], block_dim=ROWS * LANES)``); Warp's
cpu device runs it with ``enable_cpu_blocks`` (tests/test_warp_bridge.py).
"""
import warp as wp

from .lifting import Level, RetargetTables, entries4, row_span

wp.set_module_options({"enable_backward": False})

__all__ = ["LANES", "ROWS", "update_split"]

LANES = 8
ROWS = 16
_LANES = wp.constant(LANES)
_ROWS = wp.constant(ROWS)
_THREADS = wp.constant(LANES * ROWS)


@wp.kernel
def update_split(src: wp.array2d(dtype=wp.vec3), coef: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3),
                 lv: Level, rt: RetargetTables, mode: int, has_neutral: int, add_target: int):
    """One update stage of level ``lv`` on frame 0, a row per ``LANES`` lanes (see the module)."""
    block, t = wp.tid()
    i = block * _ROWS + t // _LANES
    lane = t % _LANES
    ok = i < lv.v_old
    v_old = lv.v_old
    mapped = rt.map_details != 0 and mode != 0
    plain = wp.vec3(0.0)
    maps_sum = wp.vec3(0.0)
    if ok:
        first, end, step = row_span(lv.u, i)
        stride = step * _LANES
        e = first + lane * step
        # this lane's entries e, e + stride, ...; its end one stride past its last one, so that
        # entries4 clamps to its own last entry
        lane_end = e + ((end - e + stride - 1) // stride) * stride
        while e < end:
            ja, wa, jb, wb, jc, wc, jd, wd = entries4(lv.u, e, lane_end, stride)
            da = coef[0, v_old + ja]
            db = coef[0, v_old + jb]
            dc = coef[0, v_old + jc]
            dd = coef[0, v_old + jd]
            plain = plain + wa * da + wb * db + wc * dc + wd * dd
            if mapped:
                maps_sum = maps_sum + wa * (rt.maps[v_old + ja] * da) + wb * (rt.maps[v_old + jb] * db) \
                    + wc * (rt.maps[v_old + jc] * dc) + wd * (rt.maps[v_old + jd] * dd)
            e = e + 4 * stride
    parts = wp.tile_zeros(shape=_THREADS, dtype=wp.vec3, storage="shared")
    wp.tile_scatter_masked(parts, t, plain, True)
    mparts = wp.tile_zeros(shape=_THREADS, dtype=wp.vec3, storage="shared")
    wp.tile_scatter_masked(mparts, t, maps_sum, True)
    if ok and lane == 0:
        s = wp.vec3(0.0)
        m = wp.vec3(0.0)
        for k in range(_LANES):
            s = s + parts[t + k]
            m = m + mparts[t + k]
        x = src[0, i]
        if has_neutral != 0:
            x = x - rt.source_neutral[i]
        if not mapped:
            m = s
        c = wp.vec3(0.0)
        if mode == 0:
            c = x + s
        elif mode == 1:
            c = rt.maps[i] * (x + s) - m
        else:
            c = x - m
        if add_target != 0:
            c = c + rt.target_neutral[i]
        dst[0, i] = c
