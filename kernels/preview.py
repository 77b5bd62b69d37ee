"""One preview frame in one launch spread over the GPU: the retarget's stages with a grid barrier between.

At one frame the multi-launch schedule (:mod:`.lifting`, :mod:`.split`) is latency-bound: each of its
11 launches (paper scale) costs a launch gap plus its own chain of dependent loads, and the fused
kernel (:mod:`.fused`) puts the whole frame on one SM. Here every stage runs on all blocks of one
launch (at most one block per SM, so every block is resident at once) and the blocks meet at a grid
barrier after each stage::

    stage s:   thread g of G takes rows g, g + G, ...   (an update row: LANES lanes, summed by shuffles)
    barrier:   __syncthreads; thread 0 of each block: fence, ticket = atomicAdd(counter, 1),
               wait until counter >= (ticket / blocks + 1) * blocks, fence; __syncthreads

The counter (one uint64 per pipeline and launch shape) only grows, so no launch resets it: a barrier's
target follows from the arriving block's ticket, and 2**64 tickets do not run out. That needs the count
to be a multiple of the launch's blocks when a launch starts, so a counter must serve one block count
only (the bridge makes one with each launch shape). The fences make one stage's global
writes visible to the next stage's loads on other SMs (the pattern of CUDA's cooperative grid sync).

Work buffer. The first stage reads the frame once, in order, into row 0 of ``work`` as ``S - S0``;
analysis transforms row 0 in place (coarse at ``[0, V_0)``, level-``j`` details at ``[V_j,
V_{j+1})``). Synthesis has one stage per level: level ``j``'s prediction and level ``j + 1``'s update
together, for every vertex of level ``j + 1`` (its update gathers details only, its prediction old
values only), reading the old values from one row of ``work`` and writing the other, the details from
row 0. The last stage writes ``dst = T0 + E`` once, in order. So ``src`` and ``dst`` may be pinned
host memory read and written over the bus (the bridge's host preview does that: no copies before or
after the launch); a paper-scale frame (3 levels) meets 9 barriers. Tables: :class:`.fused.FusedTables`
(predictions in sliced ELL, one thread per row in analysis and ``LANES`` lanes per row in synthesis;
updates in CSR, ``LANES`` lanes per row reading consecutive entries). The sums run in another order
than the one-thread-per-row kernels', so a frame agrees with them to float32 rounding, not bit for bit.

CUDA only (launch with ``wp.launch(preview_frame, dim=blocks * block_dim, block_dim=block_dim)``,
``blocks`` at most the device's SM count, ``block_dim`` a multiple of 32 up to
:data:`MAX_BLOCK_DIM`): on Warp's cpu device the threads of a launch run one after another, so a
barrier cannot be met there, and the snippets compile to nothing.
"""
import warp as wp

from .fused import SLICE, FusedTables, _entry, _slice_span

wp.set_module_options({"enable_backward": False})

__all__ = ["LANES", "MAX_BLOCK_DIM", "preview_frame"]

# Lanes of one update row (a power of two dividing 32: the shuffles stay within a warp).
LANES = 8
_LANES = wp.constant(LANES)
# Registers are capped at 65536 / MAX_BLOCK_DIM per thread, so a block of this size always launches.
MAX_BLOCK_DIM = 512

_GRID_SYNC = """
#if defined(__CUDA_ARCH__)
    __syncthreads();
    if (threadIdx.x == 0) {
        unsigned long long* c = reinterpret_cast<unsigned long long*>(counter.data);
        const unsigned long long blocks = gridDim.x;
        __threadfence();
        const unsigned long long ticket = atomicAdd(c, 1ull);
        const unsigned long long target = (ticket / blocks + 1ull) * blocks;
        while (*reinterpret_cast<volatile unsigned long long*>(c) < target) {
        }
        __threadfence();
    }
    __syncthreads();
#endif
"""

_LANE_SUM = """
#if defined(__CUDA_ARCH__)
    float x = v[0], y = v[1], z = v[2];
    for (int m = 1; m < LANES_; m <<= 1) {
        x += __shfl_xor_sync(0xffffffffu, x, m);
        y += __shfl_xor_sync(0xffffffffu, y, m);
        z += __shfl_xor_sync(0xffffffffu, z, m);
    }
    return wp::vec3(x, y, z);
#else
    return v;
#endif
""".replace("LANES_", str(LANES))


@wp.func_native(_GRID_SYNC)
def grid_sync(counter: wp.array(dtype=wp.uint64)):
    """Every thread of the launch waits here until all have arrived (see the module)."""
    ...


@wp.func_native(_LANE_SUM)
def lane_sum(v: wp.vec3) -> wp.vec3:
    """The sum of ``v`` over the ``LANES`` aligned lanes of a row (every lane gets it, bit for bit:
    a butterfly of commutative adds). Every thread of the warp must call it."""
    ...


@wp.func
def _predict(work: wp.array2d(dtype=wp.vec3), row: int, tb: FusedTables, j: int, k: int):
    """``sum_e w_e work[row, idx_e]`` over the prediction row of new vertex ``V_j + k`` (sliced ELL, four
    entries in flight)."""
    first, end = _slice_span(tb.pe_off, tb.pe_lvl[j], k)
    acc = wp.vec3(0.0)
    e = first
    while e < end:
        ja, wa = _entry(tb.pe_idx, tb.pe_w, e, end, SLICE)
        jb, wb = _entry(tb.pe_idx, tb.pe_w, e + SLICE, end, SLICE)
        jc, wc = _entry(tb.pe_idx, tb.pe_w, e + 2 * SLICE, end, SLICE)
        jd, wd = _entry(tb.pe_idx, tb.pe_w, e + 3 * SLICE, end, SLICE)
        acc = acc + wa * work[row, ja] + wb * work[row, jb] + wc * work[row, jc] + wd * work[row, jd]
        e = e + 4 * SLICE
    return acc


@wp.func
def _predict_part(work: wp.array2d(dtype=wp.vec3), row: int, tb: FusedTables, j: int, k: int, lane: int):
    """This lane's part of :func:`_predict` (entries ``lane``, ``lane + LANES``, ...)."""
    first, end = _slice_span(tb.pe_off, tb.pe_lvl[j], k)
    acc = wp.vec3(0.0)
    e = first + lane * SLICE
    while e < end:
        ja, wa = _entry(tb.pe_idx, tb.pe_w, e, end, SLICE)
        acc = acc + wa * work[row, ja]
        e = e + _LANES * SLICE
    return acc


@wp.func
def _update_part(work: wp.array2d(dtype=wp.vec3), tb: FusedTables, j: int, row: int, lane: int, ok: bool,
                 mapped: bool):
    """This lane's part of update row ``row`` of level ``j`` (CSR; entries ``lane``, ``lane + LANES``,
    ...): (sum_e w_e d_e, sum_e w_e M_e d_e), ``d_e`` the detail at the entry's vertex, ``M_e`` its map
    (``mapped``; else the second sum is 0)."""
    plain = wp.vec3(0.0)
    maps_sum = wp.vec3(0.0)
    if ok:
        r = tb.u_off[j] + row
        first = tb.u_ptr[r]
        end = tb.u_ptr[r + 1]
        e = first + lane
        while e < end:
            ja, wa = _entry(tb.u_idx, tb.u_w, e, end, 1)
            jb, wb = _entry(tb.u_idx, tb.u_w, e + _LANES, end, 1)
            da = work[0, ja]
            db = work[0, jb]
            plain = plain + wa * da + wb * db
            if mapped:
                maps_sum = maps_sum + wa * (tb.maps[ja] * da) + wb * (tb.maps[jb] * db)
            e = e + 2 * _LANES
    return plain, maps_sum


def _preview_frame(src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), work: wp.array2d(dtype=wp.vec3),
                  tb: FusedTables, counter: wp.array(dtype=wp.uint64), threads: int):
    """Frame 0 of ``src`` (1, V_n) -> frame 0 of ``dst`` (1, V_n); ``work`` (2, V_n) scratch; ``threads``
    = the launch's dim (blocks x block_dim); ``counter`` (1,) uint64, this pipeline's barrier counter."""
    g = wp.tid()
    n = tb.num_levels
    vn = tb.sizes[n]
    slots = threads // _LANES          # rows an update stage takes at once
    lane = g % _LANES
    mapped = tb.map_details != 0

    # S - S0 into the work row: the frame is read once, in order (it may be pinned host memory)
    for r in range((vn + threads - 1) // threads):
        i = r * threads + g
        if i < vn:
            work[0, i] = src[0, i] - tb.s0[i]
    grid_sync(counter)

    # analysis, finest to coarsest
    for jj in range(n):
        j = n - 1 - jj
        vj = tb.sizes[j]
        nj = tb.sizes[j + 1] - vj
        for r in range((nj + threads - 1) // threads):
            k = r * threads + g
            if k < nj:
                i = vj + k
                work[0, i] = work[0, i] - _predict(work, 0, tb, j, k)
        grid_sync(counter)
        if j > 0 and tb.u_nnz[j] > 0:
            for r in range((vj + slots - 1) // slots):
                row = r * slots + g // _LANES
                ok = row < vj
                plain, unused = _update_part(work, tb, j, row, lane, ok, False)
                s = lane_sum(plain)
                if ok and lane == 0:
                    work[0, row] = work[0, row] + s
            grid_sync(counter)

    # level 0: analysis update, coarse map, synthesis update (one row per LANES lanes)
    v0 = tb.sizes[0]
    for r in range((v0 + slots - 1) // slots):
        row = r * slots + g // _LANES
        ok = row < v0
        plain, maps_sum = _update_part(work, tb, 0, row, lane, ok and tb.u_nnz[0] > 0, mapped)
        s = lane_sum(plain)
        m = lane_sum(maps_sum)
        if ok and lane == 0:
            c = work[0, row] + s
            if not mapped:
                m = s
            work[0, row] = tb.maps[row] * c - m
    grid_sync(counter)

    # synthesis, coarsest to finest (details mapped where they are read). Level j's prediction and level
    # j + 1's update are one stage: vertex i of level j + 1 is (old) its value or (new) its mapped detail
    # plus its prediction, minus its update row of level j + 1, with both rows' entries over the LANES
    # lanes. The stage reads the old values from row j % 2 of ``work`` and writes row 1 - j % 2 (rows 0
    # and 1 alternate), and reads the details from row 0, where no stage before writes them. The last
    # level's prediction writes T0 + E.
    for j in range(n - 1):
        vj = tb.sizes[j]
        v1 = tb.sizes[j + 1]
        p = j % 2
        q = 1 - p
        upd = tb.u_nnz[j + 1] > 0
        for r in range((v1 + slots - 1) // slots):
            i = r * slots + g // _LANES
            ok = i < v1
            part = wp.vec3(0.0)
            if ok and i >= vj:
                part = _predict_part(work, p, tb, j, i - vj, lane)
            plain, maps_sum = _update_part(work, tb, j + 1, i, lane, ok and upd, mapped)
            if mapped:
                part = part - maps_sum
            else:
                part = part - plain
            s = lane_sum(part)
            if ok and lane == 0:
                base = wp.vec3(0.0)
                if i < vj:
                    base = work[p, i]
                else:
                    base = work[0, i]
                    if mapped:
                        base = tb.maps[i] * base
                work[q, i] = base + s
        grid_sync(counter)
    j = n - 1
    vj = tb.sizes[j]
    nj = tb.sizes[j + 1] - vj
    p = j % 2
    for r in range((vn + threads - 1) // threads):
        k = r * threads + g
        if k < nj:
            i = vj + k
            x = work[0, i]
            if mapped:
                x = tb.maps[i] * x
            dst[0, i] = x + _predict(work, p, tb, j, k) + tb.t0[i]
        elif k < vn:
            i = k - nj
            dst[0, i] = work[p, i] + tb.t0[i]


# Registers capped so that a block of MAX_BLOCK_DIM threads always launches (64K per SM): one block per
# SM must be resident for the barrier to be met.
preview_frame = wp.kernel(_preview_frame, name="preview_frame", enable_backward=False,
                          cuda_max_registers=65536 // MAX_BLOCK_DIM)
