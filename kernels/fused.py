"""The whole retarget of a block of frames in one launch: the frames live in shared memory.

One thread block (CTA) takes ``FPB`` consecutive frames (1, 2, 3, 4 or 8) and runs every stage of
``T = T0 + synthesize(M . analyze(S - S0))`` on them without leaving the block: it loads the source
frames minus the source neutral into a shared-memory tile, runs the 2n analysis and 2n synthesis
lifting stages there with a block barrier after each stage, and stores the tile plus the
target neutral once. DRAM then sees each source frame read once and each target frame written once
(the floor's 24 B per vertex-frame); the tables are read from L2, once per block of ``FPB`` frames.

Layout. The tile has one element per vertex, a ``(FPB, 3)`` float32 matrix: row ``q`` is frame
``FPB b + q`` of block ``b``. So one gather of a stencil entry reads the vertex for every frame of the
block at once and each (index, weight) entry is read once per block. The tile holds ``capacity``
vertices (a compile-time constant, :data:`CAPACITIES`); the bridge picks the smallest that fits.

Why it is safe in place. A stage writes one vertex set and reads a disjoint one (prediction: new
vertices of level j from old ones; update: old vertices from new ones; the level-0 step and the
synthesis prediction read and write their own vertex in one thread), so the rounds of a stage need
no barrier between reading and writing; one block barrier (:func:`block_sync`) after the stage orders
its writes before the next stage's reads (its writes go into the tile by a native snippet: Warp's
:func:`warp.tile_scatter_masked` would add a barrier per round).

Tables (:class:`FusedTables`, one struct, all levels concatenated, global vertex indices):

- prediction rows of all new vertices: row ``i - V_0`` is new vertex ``i`` (``p_ptr``, ``p_idx``
  old-vertex indices, ``p_w``);
- update rows of all levels: level ``j``'s row ``i`` is row ``u_off[j] + i``; ``u_idx`` are global
  vertex indices of new vertices of level ``j``; ``u_nnz[j] == 0`` marks a lazy level (skipped);
- ``sizes`` V_0..V_n; ``maps`` (V_n,) mat33, ``map_details`` (0: detail maps are the identity);
  ``s0``, ``t0`` the neutrals.

``T0`` is added once at the store (the buffer holds the displacement ``E`` throughout, so no target
residual is needed as in the multi-launch kernels); each vertex of each frame is computed by one
thread with the same operation order for any block size, so results do not depend on ``block_dim``.

The cpu form (:func:`retarget_kernel` with ``"cpu"``) runs the same stage code (one function,
:func:`_make`'s ``run_block``) with one lane per block over a scratch row of a global array instead of
a tile: Warp's cpu tiles keep their storage pointer in one static per module, so two Python threads
launching the same tile kernel at once (the bridge's ``cpu_threads``) would share it; a scratch row per
worker thread avoids that. The frame block (8 frames: 500 KB at 5,214 vertices) stays cache-resident.
"""
from typing import Any

import warp as wp

wp.set_module_options({"enable_backward": False})

__all__ = ["CAPACITIES", "FRAMES_PER_BLOCK", "LAYOUTS", "MAX_BLOCK_DIM", "SLICE", "FusedTables", "block_type",
           "retarget_kernel", "tile_bytes"]

# Vertices a tile holds; the bridge takes the smallest that fits the mesh (a kernel is compiled only
# when first launched). 5632 covers the paper scale (5,214 vertices) at 67.6 KB per frame, so three
# one-frame blocks fit an H100 SM's 228 KB; 19200 x 12 B = 230 KB is the largest one-frame tile under
# an H100's 227 KiB per block.
CAPACITIES = (1024, 2048, 4096, 5632, 8192, 12288, 16384, 19200)
FRAMES_PER_BLOCK = (1, 2, 3, 4, 8)
# Most threads per block on CUDA, per frames per block (the registers per thread are capped to fit).
MAX_BLOCK_DIM = {1: 1024, 2: 512, 3: 512, 4: 512, 8: 256}
_VERTEX_BYTES = 12
# Rows per slice of the CUDA kernels' sliced-ELL tables: one warp's rows, so a warp's read of entry e of
# its 32 rows is one 128-byte line instead of 32 lines of 32 rows' own CSR ranges.
SLICE = wp.constant(32)
# "native": sliced ELL read by a C++ gather over raw pointers (_TILE_GATHER); "slice": the same tables
# read by the Warp gather below; "packed": the C++ gather over (index, weight) pairs (_TILE_GATHER_PACKED,
# one 64-bit load per entry; the bridge's CUDA default, 2.3% faster than "native" on an H200); "csr": each
# lane walks its own CSR row (kept to time the forms on one card).
LAYOUTS = ("slice", "native", "packed", "csr")
# The cpu form reads CSR, by Warp's gather ("csr") or by a C++ one ("native", _ARRAY_GATHER).
CPU_LAYOUTS = ("csr", "native")


def tile_bytes(capacity: int, frames_per_block: int) -> int:
    """Shared memory of one block's tile in bytes."""
    return capacity * frames_per_block * _VERTEX_BYTES


@wp.struct
class FusedTables:
    sizes: wp.array(dtype=wp.int32)
    p_ptr: wp.array(dtype=wp.int32)
    p_idx: wp.array(dtype=wp.int32)
    p_w: wp.array(dtype=wp.float32)
    u_off: wp.array(dtype=wp.int32)
    u_nnz: wp.array(dtype=wp.int32)
    u_ptr: wp.array(dtype=wp.int32)
    u_idx: wp.array(dtype=wp.int32)
    u_w: wp.array(dtype=wp.float32)
    pe_lvl: wp.array(dtype=wp.int32)
    pe_off: wp.array(dtype=wp.int32)
    pe_idx: wp.array(dtype=wp.int32)
    pe_w: wp.array(dtype=wp.float32)
    pe_iw: wp.array(dtype=wp.int32)
    ue_lvl: wp.array(dtype=wp.int32)
    ue_off: wp.array(dtype=wp.int32)
    ue_idx: wp.array(dtype=wp.int32)
    ue_w: wp.array(dtype=wp.float32)
    ue_iw: wp.array(dtype=wp.int32)
    maps: wp.array(dtype=wp.mat33)
    map_details: int
    s0: wp.array(dtype=wp.vec3)
    t0: wp.array(dtype=wp.vec3)
    num_levels: int


@wp.func
def _entry(idx: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32), e: int, end: int, stride: int):
    """(index, weight) of entry ``e`` of a row whose entries lie ``stride`` apart up to ``end`` (CSR:
    stride 1; sliced ELL: :data:`SLICE`); past the end the row's last index and an exact 0 weight (adds
    an exact zero), so four entries can be issued at once."""
    c = wp.min(e, end - stride)
    return idx[c], wp.where(e < end, w[c], 0.0)


@wp.func
def _slice_span(off: wp.array(dtype=wp.int32), level_slice: int, k: int):
    """(first entry, end) of row ``k`` of a level whose first slice is ``level_slice`` in sliced ELL
    (entries :data:`SLICE` apart)."""
    s = level_slice + k // SLICE
    first = off[s] + k % SLICE
    return first, first + (off[s + 1] - off[s])


# Warp's one per-thread write into a shared tile, tile_scatter_masked, ends with a block barrier, so a
# stage of r rounds would wait r times (42 barriers per block at paper scale and 512 threads, where the
# stages need 12); the write itself, without the barrier, and one barrier per stage instead. Measured
# against the barrier per round, alternating builds (tools/probe_fused_batch.py, paper scale, 100k
# frames): H100 3 x 512 36.8 against 40.7 ms, 2 x 512 38.8 against 42.8; H200 36.2 against 40.0 and
# 36.0 against 39.2.
_TILE_PUT = "if (ok) { buf.data(wp::tile_coord(i)) = x; }"

# Four entries' products added to the accumulator ``s`` (NF frames x 3 words; vertices a..d, weights
# wa..wd) in the order of Warp's ``gather``: one product, then one add, per entry and word.
_ADD_FOUR = """
    for (int q = 0; q < NF; ++q) {
        for (int k = 0; k < 3; ++k) {
            float t = wa * a.data[q][k];
            float x = s.data[q][k] + t;
            t = wb * b.data[q][k];
            x = x + t;
            t = wc * c.data[q][k];
            x = x + t;
            t = wd * d.data[q][k];
            s.data[q][k] = x + t;
        }
    }
"""

# The sliced-ELL gather of the CUDA form in C++: the same sums as ``gather`` in the same order (one
# product, then one add, per entry and word, so nvcc contracts them as it does Warp's code and the cpu
# form adds them unfused as Warp's does), over raw pointers. Warp's array and tile indexing wraps
# negative indices and widens every offset to 64 bits: about 20 integer instructions per entry of a
# 3-frame row beside its 9 shared loads and 9 FMAs (the PTX of the "slice" form: 170 instructions per
# four entries, this one 89). Needs the rows' widths in fours (fused_tables lays them out so:
# tables.GATHERS_IN_FLIGHT), so no entry is clamped. Measured on an H200 (2026-12-24, paper scale, 100k
# frames, tools/gpu_gather.sh): 2 x 512 23.9 against 30.3 ms, 3 x 512 26.9 against 30.1; Nsight Compute
# counts 0.81 G instructions against 1.30 G at 3 x 512. Issuing the next four entries' loads before this
# four's sums measured slower (24.5 / 28.1 ms) and was dropped.
_TILE_GATHER = """
const wp::int32* __restrict__ ip = idx.data;
const wp::float32* __restrict__ wq = w.data;
const auto* __restrict__ v = &buf.data(wp::tile_coord(0));
auto s = acc;
for (int e = first; e < end; e += 4 * stride) {
    const int ja = ip[e], jb = ip[e + stride], jc = ip[e + 2 * stride], jd = ip[e + 3 * stride];
    const float wa = wq[e], wb = wq[e + stride], wc = wq[e + 2 * stride], wd = wq[e + 3 * stride];
    const auto& a = v[ja];
    const auto& b = v[jb];
    const auto& c = v[jc];
    const auto& d = v[jd];
""" + _ADD_FOUR + """}
return s;
"""

# The same gather over one array of (index, weight bits) pairs (``pe_iw``, ``ue_iw``: entry e at 2e,
# 2e + 1), so an entry is one 64-bit load instead of two 32-bit ones: at 2 x 512 the kernel's largest
# stall is these loads from L2 (Nsight Compute, 2026-12-24). Measured on an H200 (2026-12-24, paper scale,
# 100k frames, 2 x 512, alternating): 23.73-23.75 ms against 24.28-24.30 ms for the two arrays.
_TILE_GATHER_PACKED = """
#if defined(__CUDA_ARCH__)
typedef int2 entry_t;
#else
struct entry_t { wp::int32 x, y; };
#endif
auto as_float = [](wp::int32 b) { union { wp::int32 i; float f; } u; u.i = b; return u.f; };
const entry_t* __restrict__ ep = reinterpret_cast<const entry_t*>(iw.data);
const auto* __restrict__ v = &buf.data(wp::tile_coord(0));
auto s = acc;
for (int e = first; e < end; e += 4 * stride) {
    const entry_t pa = ep[e], pb = ep[e + stride], pc = ep[e + 2 * stride], pd = ep[e + 3 * stride];
    const float wa = as_float(pa.y), wb = as_float(pb.y), wc = as_float(pc.y), wd = as_float(pd.y);
    const auto& a = v[pa.x];
    const auto& b = v[pb.x];
    const auto& c = v[pc.x];
    const auto& d = v[pd.x];
""" + _ADD_FOUR + """}
return s;
"""


# The cpu form's CSR gather in C++: the same sums in the same order as ``gather`` (the last four of a
# row clamped to its last entry with weight 0, as ``_entry`` does) over the scratch row's raw pointer.
_ARRAY_GATHER = """
const wp::int32* __restrict__ ip = idx.data;
const wp::float32* __restrict__ wq = w.data;
const auto* __restrict__ v = buf.data;
auto s = acc;
const int last = end - stride;
for (int e = first; e < end; e += 4 * stride) {
    const int eb = e + stride, ec = e + 2 * stride, ed = e + 3 * stride;
    const int ja = ip[e], jb = ip[eb < end ? eb : last], jc = ip[ec < end ? ec : last],
              jd = ip[ed < end ? ed : last];
    const float wa = wq[e], wb = eb < end ? wq[eb] : 0.0f, wc = ec < end ? wq[ec] : 0.0f,
                wd = ed < end ? wq[ed] : 0.0f;
    const auto& a = v[ja];
    const auto& b = v[jb];
    const auto& c = v[jc];
    const auto& d = v[jd];
""" + _ADD_FOUR + """}
return s;
"""


@wp.func_native("WP_TILE_SYNC();")
def block_sync():
    """The block barrier that ends a stage: Warp's own (``__syncthreads`` on CUDA; on cpu the lanes'
    barrier where ``enable_cpu_blocks`` gives a block real lanes, else nothing)."""
    ...


@wp.func
def _no_sync():
    """The cpu form's stage end: a block is one lane, nothing to wait for."""
    pass


def _make(fpb: int, capacities):
    """The cpu kernel (scratch array) and one CUDA kernel per tile capacity, for ``fpb`` frames per block."""
    nf = wp.constant(fpb)
    Block = wp.types.matrix(shape=(fpb, 3), dtype=wp.float32)

    def put(buf: wp.array(dtype=Block), i: int, x: Block, ok: bool):
        """Write one vertex of the block (scratch array: one lane, nothing to wait for)."""
        if ok:
            buf[i] = x

    put = wp.func(put, name=f"put_f{fpb}_cpu")

    def gather(buf: Any, idx: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32), first: int, end: int,
               stride: int, acc: Block):
        """``acc + sum_e w_e buf[idx_e]`` over a row's entries first, first + stride, .. < end, four in
        flight."""
        e = first
        while e < end:
            ja, wa = _entry(idx, w, e, end, stride)
            jb, wb = _entry(idx, w, e + stride, end, stride)
            jc, wc = _entry(idx, w, e + 2 * stride, end, stride)
            jd, wd = _entry(idx, w, e + 3 * stride, end, stride)
            acc = acc + wa * buf[ja] + wb * buf[jb] + wc * buf[jc] + wd * buf[jd]
            e = e + 4 * stride
        return acc

    gather = wp.func(gather, name=f"gather_f{fpb}")

    def gather_mapped(buf: Any, idx: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32),
                      maps: wp.array(dtype=wp.mat33), first: int, end: int, stride: int, acc: Block):
        """``acc + sum_e w_e buf[idx_e] M_(idx_e)^T`` (each frame row mapped by its coefficient map)."""
        e = first
        while e < end:
            ja, wa = _entry(idx, w, e, end, stride)
            jb, wb = _entry(idx, w, e + stride, end, stride)
            acc = acc + wa * (buf[ja] * wp.transpose(maps[ja])) + wb * (buf[jb] * wp.transpose(maps[jb]))
            e = e + 2 * stride
        return acc

    gather_mapped = wp.func(gather_mapped, name=f"gather_mapped_f{fpb}")

    # Row readers, one set per table layout: the prediction row of new vertex V_j + k, the update row of
    # old vertex i of level j (plain and mapped). CSR (the cpu form: one lane walks each row) and
    # sliced ELL (the CUDA form: a warp's 32 rows interleaved).
    def csr_readers(gather, suffix: str):
        """The CSR row readers (one lane walks a row) over one gather."""
        def p_row_csr(buf: Any, tb: FusedTables, j: int, k: int, acc: Block):
            row = tb.sizes[j] + k - tb.sizes[0]
            return gather(buf, tb.p_idx, tb.p_w, tb.p_ptr[row], tb.p_ptr[row + 1], 1, acc)

        def u_row_csr(buf: Any, tb: FusedTables, j: int, i: int, acc: Block):
            row = tb.u_off[j] + i
            return gather(buf, tb.u_idx, tb.u_w, tb.u_ptr[row], tb.u_ptr[row + 1], 1, acc)

        def u_row_mapped_csr(buf: Any, tb: FusedTables, j: int, i: int, acc: Block):
            row = tb.u_off[j] + i
            return gather_mapped(buf, tb.u_idx, tb.u_w, tb.maps, tb.u_ptr[row], tb.u_ptr[row + 1], 1, acc)

        return tuple(wp.func(fn, name=f"{fn.__name__}_f{fpb}{suffix}")
                     for fn in (p_row_csr, u_row_csr, u_row_mapped_csr))

    def slice_readers(gather, suffix: str):
        """The sliced-ELL row readers (entries :data:`SLICE` apart) over one gather of the CUDA form."""
        def p_row_slice(buf: Any, tb: FusedTables, j: int, k: int, acc: Block):
            first, end = _slice_span(tb.pe_off, tb.pe_lvl[j], k)
            return gather(buf, tb.pe_idx, tb.pe_w, first, end, SLICE, acc)

        def u_row_slice(buf: Any, tb: FusedTables, j: int, i: int, acc: Block):
            first, end = _slice_span(tb.ue_off, tb.ue_lvl[j], i)
            return gather(buf, tb.ue_idx, tb.ue_w, first, end, SLICE, acc)

        def u_row_mapped_slice(buf: Any, tb: FusedTables, j: int, i: int, acc: Block):
            first, end = _slice_span(tb.ue_off, tb.ue_lvl[j], i)
            return gather_mapped(buf, tb.ue_idx, tb.ue_w, tb.maps, first, end, SLICE, acc)

        return tuple(wp.func(fn, name=f"{fn.__name__}_f{fpb}{suffix}")
                     for fn in (p_row_slice, u_row_slice, u_row_mapped_slice))

    def packed_readers(gather, suffix: str):
        """The sliced-ELL row readers over the (index, weight bits) pairs (``pe_iw``, ``ue_iw``); the
        mapped update rows read the two arrays, as in the other forms."""
        def p_row_packed(buf: Any, tb: FusedTables, j: int, k: int, acc: Block):
            first, end = _slice_span(tb.pe_off, tb.pe_lvl[j], k)
            return gather(buf, tb.pe_iw, first, end, SLICE, acc)

        def u_row_packed(buf: Any, tb: FusedTables, j: int, i: int, acc: Block):
            first, end = _slice_span(tb.ue_off, tb.ue_lvl[j], i)
            return gather(buf, tb.ue_iw, first, end, SLICE, acc)

        def u_row_mapped_packed(buf: Any, tb: FusedTables, j: int, i: int, acc: Block):
            first, end = _slice_span(tb.ue_off, tb.ue_lvl[j], i)
            return gather_mapped(buf, tb.ue_idx, tb.ue_w, tb.maps, first, end, SLICE, acc)

        return tuple(wp.func(fn, name=f"{fn.__name__}_f{fpb}{suffix}")
                     for fn in (p_row_packed, u_row_packed, u_row_mapped_packed))

    readers = {"csr": csr_readers(gather, ""), "slice": slice_readers(gather, "")}

    def make_body(put, sync, suffix: str, row_readers):
        """The stages of one block, written once, with the vertex writer ``put`` of one buffer kind,
        the block barrier ``sync`` that ends each stage and the row readers of one table layout."""
        p_row, u_row, u_row_mapped = row_readers

        def run_block(buf: Any, src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), tb: FusedTables,
                      block: int, lane: int, bd: int):
            """Every stage of the retarget for the frames of ``block``; ``lane`` of ``bd`` threads."""
            frames = dst.shape[0]
            f0 = block * nf
            real = wp.min(nf, frames - f0)                  # frames of this block that exist
            vn = tb.sizes[tb.num_levels]
            v0 = tb.sizes[0]

            # load S - S0 (rows past the last frame repeat it, so every value is finite)
            rounds = (vn + bd - 1) // bd
            for r in range(rounds):
                i = r * bd + lane
                ok = i < vn
                x = Block()
                if ok:
                    n = tb.s0[i]
                    for q in range(nf):
                        x[q] = src[f0 + wp.min(q, real - 1), i] - n
                put(buf, i, x, ok)
            sync()

            # analysis, finest to coarsest
            for jj in range(tb.num_levels):
                j = tb.num_levels - 1 - jj
                vj = tb.sizes[j]
                nj = tb.sizes[j + 1] - vj
                rounds = (nj + bd - 1) // bd
                for r in range(rounds):
                    k = r * bd + lane
                    ok = k < nj
                    d = Block()
                    if ok:
                        d = buf[vj + k] - p_row(buf, tb, j, k, Block())
                    put(buf, vj + k, d, ok)
                sync()
                if j > 0 and tb.u_nnz[j] > 0:
                    rounds = (vj + bd - 1) // bd
                    for r in range(rounds):
                        i = r * bd + lane
                        ok = i < vj
                        c = Block()
                        if ok:
                            c = u_row(buf, tb, j, i, buf[i])
                        put(buf, i, c, ok)
                    sync()

            # level 0: analysis update, coarse map, synthesis update in one thread per base vertex
            rounds = (v0 + bd - 1) // bd
            for r in range(rounds):
                i = r * bd + lane
                ok = i < v0
                c = Block()
                if ok:
                    c = buf[i]
                    back = Block()
                    if tb.u_nnz[0] > 0:
                        c = u_row(buf, tb, 0, i, c)
                        if tb.map_details != 0:
                            back = u_row_mapped(buf, tb, 0, i, back)
                        else:
                            back = u_row(buf, tb, 0, i, back)
                    c = c * wp.transpose(tb.maps[i]) - back
                put(buf, i, c, ok)
            sync()

            # synthesis, coarsest to finest (the details are mapped where they are read)
            for j in range(tb.num_levels):
                vj = tb.sizes[j]
                nj = tb.sizes[j + 1] - vj
                if j > 0 and tb.u_nnz[j] > 0:
                    rounds = (vj + bd - 1) // bd
                    for r in range(rounds):
                        i = r * bd + lane
                        ok = i < vj
                        c = Block()
                        if ok:
                            if tb.map_details != 0:
                                c = buf[i] - u_row_mapped(buf, tb, j, i, Block())
                            else:
                                c = buf[i] - u_row(buf, tb, j, i, Block())
                        put(buf, i, c, ok)
                    sync()
                rounds = (nj + bd - 1) // bd
                for r in range(rounds):
                    k = r * bd + lane
                    ok = k < nj
                    x = Block()
                    if ok:
                        i = vj + k
                        x = buf[i]
                        if tb.map_details != 0:
                            x = x * wp.transpose(tb.maps[i])
                        x = p_row(buf, tb, j, k, x)
                    put(buf, vj + k, x, ok)
                sync()

            # store T0 + E for the block's real frames
            rounds = (vn + bd - 1) // bd
            for r in range(rounds):
                i = r * bd + lane
                if i < vn:
                    x = buf[i]
                    t = tb.t0[i]
                    for q in range(nf):
                        if q < real:
                            dst[f0 + q, i] = x[q] + t

        return wp.func(run_block, name=f"run_block_f{fpb}_{suffix}")

    kernels = {}
    for form, row_readers in (("csr", readers["csr"]),
                              ("native", csr_readers(_array_gather(fpb, Block), "_cpu_native"))):
        kernels["cpu", form] = _make_cpu(fpb, Block, form, make_body(put, _no_sync, f"cpu_{form}", row_readers))
    for capacity in capacities:
        tile_put = _tile_put(capacity, fpb, Block)
        forms = dict(readers, native=slice_readers(_tile_gather(capacity, fpb, Block), f"_c{capacity}_native"),
                     packed=packed_readers(_tile_gather_packed(capacity, fpb, Block), f"_c{capacity}_packed"))
        for layout in LAYOUTS:
            body = make_body(tile_put, block_sync, f"c{capacity}_{layout}", forms[layout])
            kernels[capacity, layout] = _make_tiled(capacity, fpb, Block, layout, body)
    return kernels


def _make_cpu(fpb: int, Block, form: str, run_block):
    def retarget_cpu(src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), tb: FusedTables,
                     scratch: wp.array2d(dtype=Block), slot: int):
        block = wp.tid()
        run_block(scratch[slot], src, dst, tb, block, 0, 1)

    suffix = "" if form == "csr" else f"_{form}"
    return wp.kernel(retarget_cpu, name=f"retarget_fused_cpu_f{fpb}{suffix}", module="unique",
                     enable_backward=False)


def _array_gather(fpb: int, Block):
    snippet = _ARRAY_GATHER.replace("NF", str(fpb))

    @wp.func_native(snippet)
    def gather(buf: wp.array(dtype=Block), idx: wp.array(dtype=wp.int32), w: wp.array(dtype=wp.float32),
               first: int, end: int, stride: int, acc: Block) -> Block:
        """``acc + sum_e w_e buf[idx_e]`` over a CSR row of the cpu form's scratch row, in C++."""
        ...

    return gather


def _tile_put(capacity: int, fpb: int, Block):
    def put(buf: wp.tile(dtype=Block, shape=(capacity,)), i: int, x: Block, ok: bool):
        """Write one vertex of the block into its shared tile, with no barrier: the rounds of a stage
        write disjoint vertices and read none of them, so one :func:`block_sync` ends the stage."""
        ...

    put.__qualname__ = f"put_f{fpb}_c{capacity}"
    return wp.func_native(_TILE_PUT)(put)


def _tile_gather(capacity: int, fpb: int, Block):
    snippet = _TILE_GATHER.replace("NF", str(fpb))

    # the decorator form: Warp takes a native function's return type only under @wp.func_native
    @wp.func_native(snippet)
    def gather(buf: wp.tile(dtype=Block, shape=(capacity,)), idx: wp.array(dtype=wp.int32),
               w: wp.array(dtype=wp.float32), first: int, end: int, stride: int, acc: Block) -> Block:
        """``acc + sum_e w_e buf[idx_e]`` over a sliced-ELL row (widths in fours), in C++."""
        ...

    return gather


def _tile_gather_packed(capacity: int, fpb: int, Block):
    snippet = _TILE_GATHER_PACKED.replace("NF", str(fpb))

    @wp.func_native(snippet)
    def gather(buf: wp.tile(dtype=Block, shape=(capacity,)), iw: wp.array(dtype=wp.int32), first: int, end: int,
               stride: int, acc: Block) -> Block:
        """``acc + sum_e w_e buf[idx_e]`` over a sliced-ELL row of (index, weight bits) pairs, in C++."""
        ...

    return gather


def _make_tiled(capacity: int, fpb: int, Block, layout: str, run_block):
    cap = wp.constant(capacity)

    def retarget(src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), tb: FusedTables):
        block, lane = wp.tid()
        buf = wp.tile_zeros(shape=cap, dtype=Block, storage="shared")
        run_block(buf, src, dst, tb, block, lane, wp.block_dim())

    # Registers capped so that a block of MAX_BLOCK_DIM[fpb] threads always launches (64K per SM).
    return wp.kernel(retarget, name=f"retarget_fused_c{capacity}_f{fpb}_{layout}", module="unique",
                     enable_backward=False, cuda_max_registers=min(255, 65536 // MAX_BLOCK_DIM[fpb]))


_KERNELS = {f: _make(f, CAPACITIES) for f in FRAMES_PER_BLOCK}


def retarget_kernel(capacity: int | str, frames_per_block: int, layout: str = "native") -> wp.Kernel:
    """The fused retarget kernel for ``frames_per_block`` frames per block.

    capacity : a tile capacity of :data:`CAPACITIES` (CUDA; launch with ``wp.launch_tiled(kernel,
        dim=ceil(F / frames_per_block), inputs=[src, dst, tables], block_dim=...)``), or ``"cpu"``: the
        cpu form, ``wp.launch(kernel, dim=ceil(F / frames_per_block), inputs=[src, dst, tables,
        scratch, slot])`` with ``scratch`` a (slots, V_n) array of :func:`block_type` and ``slot`` the
        row this launch may use (concurrent launches need distinct rows).
    layout : the tables the CUDA form reads and how: ``"native"`` (sliced ELL, a warp's 32 rows
        interleaved, rows' widths in fours, read by a C++ gather), ``"slice"`` (the same tables read by
        Warp code), ``"packed"`` (the C++ gather over (index, weight bits) pairs; the bridge's default) or
        ``"csr"`` (each lane walks its own row); the others kept to time the forms on one card. The cpu
        form reads CSR rows, by the C++ gather (``"native"``) or Warp's (``"csr"``): :data:`CPU_LAYOUTS`.

    ``src``, ``dst``: (F, V_n) vec3 float32; they may be the same array (a block reads its frames
    before it writes them). ``tables``: a :class:`FusedTables`."""
    if capacity == "cpu":
        if layout not in CPU_LAYOUTS:
            raise ValueError(f"the cpu form's layout must be one of {CPU_LAYOUTS}, got {layout!r}")
        return _KERNELS[frames_per_block]["cpu", layout]
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    return _KERNELS[frames_per_block][capacity, layout]


def block_type(frames_per_block: int):
    """The (frames_per_block, 3) float32 matrix type of one vertex of a frame block."""
    return wp.types.matrix(shape=(frames_per_block, 3), dtype=wp.float32)
