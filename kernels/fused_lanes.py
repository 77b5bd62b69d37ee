"""The fused retarget with one lane per frame: :mod:`.fused`'s stages, each thread one (vertex, frame).

:mod:`.fused`'s CUDA form gives a thread one vertex of all ``FPB`` frames of its block: every stencil
entry gathers a ``(FPB, 3)`` matrix from shared memory (9 words at ``FPB = 3``) for 32 random
vertices per warp, and the accumulators hold ``FPB x 3`` values. Nsight Compute on an H200 (3 frames x
512 threads, paper scale): shared loads 2.3-way bank conflicted (57% of their wavefronts), the L1
pipe 64% busy, 121 registers per thread, so one 512-thread block per SM and 0.69 eligible warps per
scheduler. Here lanes ``FPB q + 0 .. FPB q + FPB - 1`` of a warp take frames ``0 .. FPB - 1`` of one
row, so a warp serves ``G = 32 // FPB`` rows (at ``FPB = 3`` lanes 30 and 31 idle)::

    warp lanes   0  1  2 | 3  4  5 | ... | 27 28 29 | 30 31
    (row, frame) r0 f0 f1 f2 | r1 f0 f1 f2 | ... | r9 f0 f1 f2 | idle

The tile is the same ``capacity x FPB`` vec3 (vertex ``j``'s frame ``q`` at ``j FPB + q``, the memory
of :mod:`.fused`'s ``(FPB, 3)`` element), a lane gathers only its own frame's 3 words, the ``FPB``
lanes of a row read the same (index, weight) entry (one broadcast), and a thread's accumulator is one
vec3, so registers fit 1024 threads per block. Each (vertex, frame) value is computed by one thread
in the same operation order as :mod:`.fused`, so the two forms agree to rounding of the 4-entry
grouping only (the same grouping: bit for bit up to the compiler's contractions).

Tables: :class:`.fused.FusedTables`' sliced-ELL arrays (``pe_*``, ``ue_*``); a warp's ``G`` rows span
at most two 32-row slices. CUDA only (``wp.launch_tiled``); Warp's cpu device runs it with
``enable_cpu_blocks`` (tests/test_fused.py).
"""
import warp as wp

from .fused import CAPACITIES, SLICE, FusedTables, _slice_entry

wp.set_module_options({"enable_backward": False})

__all__ = ["FRAMES_PER_BLOCK", "MAX_BLOCK_DIM", "retarget_kernel"]

FRAMES_PER_BLOCK = (1, 2, 3, 4)
MAX_BLOCK_DIM = 1024          # registers capped at 64 per thread so that 1024 threads always launch


def _make(fpb: int, capacity: int):
    nf = wp.constant(fpb)
    rows_per_warp = wp.constant(32 // fpb)
    size = wp.constant(capacity * fpb)

    def gather(buf: wp.tile(dtype=wp.vec3, shape=(capacity * fpb,)), idx: wp.array(dtype=wp.int32),
               w: wp.array(dtype=wp.float32), base: int, width: int, q: int, acc: wp.vec3):
        """``acc + sum_e w_e buf[idx_e FPB + q]`` over a sliced-ELL row, four entries in flight."""
        e = int(0)
        while e < width:
            ja, wa = _slice_entry(idx, w, base, e, width)
            jb, wb = _slice_entry(idx, w, base, e + 1, width)
            jc, wc = _slice_entry(idx, w, base, e + 2, width)
            jd, wd = _slice_entry(idx, w, base, e + 3, width)
            acc = acc + wa * buf[ja * nf + q] + wb * buf[jb * nf + q] + wc * buf[jc * nf + q] + wd * buf[jd * nf + q]
            e = e + 4
        return acc

    gather = wp.func(gather, name=f"lanes_gather_f{fpb}_c{capacity}")

    def gather_mapped(buf: wp.tile(dtype=wp.vec3, shape=(capacity * fpb,)), idx: wp.array(dtype=wp.int32),
                      w: wp.array(dtype=wp.float32), maps: wp.array(dtype=wp.mat33), base: int, width: int, q: int,
                      acc: wp.vec3):
        """``acc + sum_e w_e M_(idx_e) buf[idx_e FPB + q]`` (the coefficient map of each entry)."""
        e = int(0)
        while e < width:
            ja, wa = _slice_entry(idx, w, base, e, width)
            jb, wb = _slice_entry(idx, w, base, e + 1, width)
            acc = acc + wa * (maps[ja] * buf[ja * nf + q]) + wb * (maps[jb] * buf[jb * nf + q])
            e = e + 2
        return acc

    gather_mapped = wp.func(gather_mapped, name=f"lanes_gather_mapped_f{fpb}_c{capacity}")

    def p_row(buf: wp.tile(dtype=wp.vec3, shape=(capacity * fpb,)), tb: FusedTables, j: int, k: int, q: int,
              acc: wp.vec3):
        s = tb.pe_lvl[j] + k // SLICE
        start = tb.pe_off[s]
        return gather(buf, tb.pe_idx, tb.pe_w, start + k % SLICE, (tb.pe_off[s + 1] - start) // SLICE, q, acc)

    def u_row(buf: wp.tile(dtype=wp.vec3, shape=(capacity * fpb,)), tb: FusedTables, j: int, i: int, q: int,
              acc: wp.vec3):
        s = tb.ue_lvl[j] + i // SLICE
        start = tb.ue_off[s]
        return gather(buf, tb.ue_idx, tb.ue_w, start + i % SLICE, (tb.ue_off[s + 1] - start) // SLICE, q, acc)

    def u_row_mapped(buf: wp.tile(dtype=wp.vec3, shape=(capacity * fpb,)), tb: FusedTables, j: int, i: int, q: int,
                     acc: wp.vec3):
        s = tb.ue_lvl[j] + i // SLICE
        start = tb.ue_off[s]
        return gather_mapped(buf, tb.ue_idx, tb.ue_w, tb.maps, start + i % SLICE,
                             (tb.ue_off[s + 1] - start) // SLICE, q, acc)

    p_row = wp.func(p_row, name=f"lanes_p_row_f{fpb}_c{capacity}")
    u_row = wp.func(u_row, name=f"lanes_u_row_f{fpb}_c{capacity}")
    u_row_mapped = wp.func(u_row_mapped, name=f"lanes_u_row_mapped_f{fpb}_c{capacity}")

    def retarget(src: wp.array2d(dtype=wp.vec3), dst: wp.array2d(dtype=wp.vec3), tb: FusedTables):
        block, lane = wp.tid()
        buf = wp.tile_zeros(shape=size, dtype=wp.vec3, storage="shared")
        bd = wp.block_dim()
        frames = dst.shape[0]
        f0 = block * nf
        real = wp.min(nf, frames - f0)
        vn = tb.sizes[tb.num_levels]
        v0 = tb.sizes[0]
        # this lane's frame q and its row slot of the round; a warp's lanes past its rows x FPB stay idle
        # (a partial last warp of bd % 32 lanes holds (bd % 32) // FPB rows)
        warp = lane // 32
        within = lane % 32
        q = within % nf
        rows_here = wp.min(32, bd - warp * 32) // nf
        active = within < rows_here * nf
        slot = warp * rows_per_warp + within // nf
        per_round = (bd // 32) * rows_per_warp + (bd % 32) // nf
        fq = f0 + wp.min(q, real - 1)           # frames past the last repeat it: every value finite

        # load S - S0
        rounds = (vn + per_round - 1) // per_round
        for r in range(rounds):
            i = r * per_round + slot
            ok = active and i < vn
            x = wp.vec3()
            if ok:
                x = src[fq, i] - tb.s0[i]
            wp.tile_scatter_masked(buf, wp.where(ok, i * nf + q, 0), x, ok)

        # analysis, finest to coarsest
        for jj in range(tb.num_levels):
            j = tb.num_levels - 1 - jj
            vj = tb.sizes[j]
            nj = tb.sizes[j + 1] - vj
            rounds = (nj + per_round - 1) // per_round
            for r in range(rounds):
                k = r * per_round + slot
                ok = active and k < nj
                d = wp.vec3()
                if ok:
                    d = buf[(vj + k) * nf + q] - p_row(buf, tb, j, k, q, wp.vec3())
                wp.tile_scatter_masked(buf, wp.where(ok, (vj + k) * nf + q, 0), d, ok)
            if j > 0 and tb.u_nnz[j] > 0:
                rounds = (vj + per_round - 1) // per_round
                for r in range(rounds):
                    i = r * per_round + slot
                    ok = active and i < vj
                    c = wp.vec3()
                    if ok:
                        c = u_row(buf, tb, j, i, q, buf[i * nf + q])
                    wp.tile_scatter_masked(buf, wp.where(ok, i * nf + q, 0), c, ok)

        # level 0: analysis update, coarse map, synthesis update in one thread per base (vertex, frame)
        rounds = (v0 + per_round - 1) // per_round
        for r in range(rounds):
            i = r * per_round + slot
            ok = active and i < v0
            c = wp.vec3()
            if ok:
                c = buf[i * nf + q]
                back = wp.vec3()
                if tb.u_nnz[0] > 0:
                    c = u_row(buf, tb, 0, i, q, c)
                    if tb.map_details != 0:
                        back = u_row_mapped(buf, tb, 0, i, q, back)
                    else:
                        back = u_row(buf, tb, 0, i, q, back)
                c = tb.maps[i] * c - back
            wp.tile_scatter_masked(buf, wp.where(ok, i * nf + q, 0), c, ok)

        # synthesis, coarsest to finest (the details are mapped where they are read)
        for j in range(tb.num_levels):
            vj = tb.sizes[j]
            nj = tb.sizes[j + 1] - vj
            if j > 0 and tb.u_nnz[j] > 0:
                rounds = (vj + per_round - 1) // per_round
                for r in range(rounds):
                    i = r * per_round + slot
                    ok = active and i < vj
                    c = wp.vec3()
                    if ok:
                        if tb.map_details != 0:
                            c = buf[i * nf + q] - u_row_mapped(buf, tb, j, i, q, wp.vec3())
                        else:
                            c = buf[i * nf + q] - u_row(buf, tb, j, i, q, wp.vec3())
                    wp.tile_scatter_masked(buf, wp.where(ok, i * nf + q, 0), c, ok)
            rounds = (nj + per_round - 1) // per_round
            for r in range(rounds):
                k = r * per_round + slot
                ok = active and k < nj
                x = wp.vec3()
                if ok:
                    i = vj + k
                    x = buf[i * nf + q]
                    if tb.map_details != 0:
                        x = tb.maps[i] * x
                    x = p_row(buf, tb, j, k, q, x)
                wp.tile_scatter_masked(buf, wp.where(ok, (vj + k) * nf + q, 0), x, ok)

        # store T0 + E for the block's real frames
        rounds = (vn + per_round - 1) // per_round
        for r in range(rounds):
            i = r * per_round + slot
            if active and i < vn and q < real:
                dst[f0 + q, i] = buf[i * nf + q] + tb.t0[i]

    return wp.kernel(retarget, name=f"retarget_fused_lanes_c{capacity}_f{fpb}", module="unique",
                     enable_backward=False, cuda_max_registers=65536 // MAX_BLOCK_DIM)


_KERNELS = {(f, c): _make(f, c) for f in FRAMES_PER_BLOCK for c in CAPACITIES}


def retarget_kernel(capacity: int, frames_per_block: int) -> wp.Kernel:
    """The frame-lane fused kernel: launch with ``wp.launch_tiled(kernel, dim=ceil(F / frames_per_block),
    inputs=[src, dst, tables], block_dim=...)`` (a multiple of 32 up to :data:`MAX_BLOCK_DIM`, or fewer
    than 32 threads: then one partial warp)."""
    return _KERNELS[frames_per_block, capacity]
