"""The retarget with global details as the identity plus a correction through the base mesh.

With global details (the paper's rule, ``M_i = I`` for every detail coefficient) the retarget
``T = T0 + synthesize(M . analyze(E))``, ``E = S - S0``, is, exactly in real arithmetic::

    T = T0 + E + B (M - I) R E

because ``synthesize(analyze(E)) = E`` and ``M - I`` is zero but on the V_0 base coefficients. ``R``
(V_0, V_n) is the analysis read at the base vertices (rows ``:V_0`` of the whole analysis operator) and
``B`` (V_n, V_0) the synthesis of base coefficients alone (zero details: the update stages add nothing,
so ``B`` is Butterfly subdivision of the base, the prediction stages only). Per frame that is two
products instead of 4n lifting stages with a barrier each:

1. :func:`project_kernel`: ``R E``, (F, V_0) vec3 per split of the fine vertices (the correction adds
   the splits and applies ``M - I``; the plain form writes ``(M - I) R E`` itself). ``R`` is dense in
   practice (Lounsbery's analysis reaches 55 of ICT's 97 base vertices from a fine vertex on average),
   so this is a matrix product, (V_0 x V_n) times (V_n x 3F), of V_0 x 3 multiply-adds per vertex-frame:
   compute-bound with the operands in registers, not latency-bound on table loads as the lifting stages.
2. :func:`correct_kernel`: ``T = T0 + E + B C``, one pass over the frames; ``B`` is sparse (15.3 base
   vertices per fine vertex on ICT's 3-level crop, 19.5 at 5 levels) and a block's C rows sit in shared
   memory. A warp takes 32 consecutive fine vertices, whose rows of B read the same few base vertices:
   it walks the union of their base vertices (33.5 on average at 3 levels, 24.0 at 5; a row's own
   entries 15.3 / 19.5, its slice's widest 19.9 / 21.8), every lane the same one at a time, so each
   shared-memory read is one broadcast instead of 32 lanes' reads of 32 rows.

DRAM sees the source frames twice (once per kernel) and the target frames once. Both kernels have a
plain form (one thread per output, every device: the cpu path, a reference, slow: 64 paper-scale frames
in 138 ms against 8 ms for the fused cpu kernel on a 2-core VM, so ``kernel="auto"`` never takes it on
cpu) and a tiled form (CUDA, and Warp's cpu device with ``enable_cpu_blocks`` in the tests):

- project, tiled: a block of :data:`PROJECT_THREADS` threads takes :data:`PROJECT_FRAMES` frames and up
  to :data:`PROJECT_ROWS` base vertices; it walks the fine vertices in chunks of :data:`PROJECT_CHUNK`,
  each chunk's ``E`` (transposed: one row of ``3 x frames`` words per vertex) and ``R^T`` rows double-
  buffered in shared memory, the next chunk's loads in registers while this one is multiplied. Thread
  ``(tm, tn) = (lane // 16, lane % 16)`` keeps an 8 x 12 block of ``R E`` in registers: base vertices
  ``8 tm ..``, frames ``4 tn ..`` (12 words: 4 frames x 3). Per fine vertex it reads 8 + 12 words from
  shared memory (vector loads) for 96 multiply-adds.
- correct, tiled: a block takes :data:`CORRECT_FRAMES` frames; it loads their C rows into shared memory
  (one row of ``3 x frames`` words per base vertex, padded so that rows fall in distinct banks) and its
  warps walk slices of 32 fine vertices, a warp per (slice, group of 8 frames), one vertex per lane.

Accuracy. ``E`` and ``T0 + E`` are formed as in the other kernels; the product runs in float32 over
V_n terms, and its result enters through ``M - I`` (a few percent of ``c`` for a scale near 1), so
its rounding reaches the output scaled down. Not bit for bit with the lifting kernels.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

__all__ = ["PROJECT_THREADS", "PROJECT_FRAMES", "PROJECT_ROWS", "PROJECT_CHUNK", "CORRECT_FRAMES", "CORRECT_THREADS",
           "CORRECT_CAPACITIES", "SLICE", "CoarseTables", "project_plain", "correct_plain", "project_kernel",
           "correct_kernel"]

PROJECT_THREADS = 256
PROJECT_FRAMES = 64
PROJECT_ROWS = 128            # base vertices per block (16 thread rows x 8); R^T is padded to a multiple
# Fine vertices per shared-memory chunk of the projection. Measured on an H200 (2026-12-25, the kernel
# alone, tools/probe_coarse.py): 32 against 16 and 8, paper scale 100k frames 12.46 / 15.75 / 14.66 ms,
# 10k 1.65 / 2.04 / 1.99; production 20,000 frames 46.2 / 59.5 / 55.1, 2,000 5.26 / 6.95 / 6.49.
PROJECT_CHUNK = 32
_PROJECT_STRIDE = 3 * PROJECT_FRAMES + 4     # words per vertex row of the E chunk: +4 spreads the stores' banks
CORRECT_FRAMES = 32
CORRECT_THREADS = 256
_CORRECT_STRIDE = 3 * CORRECT_FRAMES + 4     # words per base-vertex row of C: rows k, k + 1 in other banks
SLICE = 32


@wp.struct
class CoarseTables:
    """The two products' tables. ``rt`` (V_n, P) float32: R^T, columns padded to ``P`` (a multiple of
    :data:`PROJECT_ROWS`) with zeros; ``dmaps`` (V_0,) mat33: ``M_i - I``; ``b_ptr``, ``b_idx``, ``b_w``:
    B in CSR (the plain form); ``b_off`` (slices + 1,), ``b_u`` (entries,) int32 and ``b_uw`` (32 x entries,)
    float32: B by slices of 32 rows (the tiled form), slice ``s`` a dense (32, U_s) block over the union
    ``U_s`` of its rows' base vertices: entry ``e`` of ``off[s] .. off[s + 1]`` is base vertex ``b_u[e]``
    with row ``r``'s weight at ``b_uw[32 e + r]`` (zero where row r does not read it); ``s0``, ``t0``
    (V_n,) vec3."""
    rt: wp.array2d(dtype=wp.float32)
    dmaps: wp.array(dtype=wp.mat33)
    b_ptr: wp.array(dtype=wp.int32)
    b_idx: wp.array(dtype=wp.int32)
    b_w: wp.array(dtype=wp.float32)
    b_off: wp.array(dtype=wp.int32)
    b_u: wp.array(dtype=wp.int32)
    b_uw: wp.array(dtype=wp.float32)
    s0: wp.array(dtype=wp.vec3)
    t0: wp.array(dtype=wp.vec3)


# -- plain forms: one thread per output ------------------------------------------------------------------

@wp.kernel
def project_plain(src: wp.array2d(dtype=wp.vec3), tb: CoarseTables, dst: wp.array2d(dtype=wp.vec3)):
    """dst[f, k] = (M_k - I) sum_v R[k, v] (src[f, v] - s0[v]); dim (F, V_0)."""
    f, k = wp.tid()
    c = wp.vec3()
    for v in range(src.shape[1]):
        c = c + tb.rt[v, k] * (src[f, v] - tb.s0[v])
    dst[f, k] = tb.dmaps[k] * c


@wp.kernel
def correct_plain(src: wp.array2d(dtype=wp.vec3), coarse: wp.array2d(dtype=wp.vec3), tb: CoarseTables,
                  dst: wp.array2d(dtype=wp.vec3)):
    """dst[f, v] = t0[v] + (src[f, v] - s0[v]) + sum_e B[v, e] coarse[f, e]; dim (F, V_n). ``dst`` may be
    ``src``."""
    f, v = wp.tid()
    acc = wp.vec3()
    for e in range(tb.b_ptr[v], tb.b_ptr[v + 1]):
        acc = acc + tb.b_w[e] * coarse[f, tb.b_idx[e]]
    dst[f, v] = tb.t0[v] + (src[f, v] - tb.s0[v]) + acc


# -- tiled forms -----------------------------------------------------------------------------------------

_VEC = """
#if !defined(__CUDA_ARCH__)
#define WW_LD4(p) (float4{(p)[0], (p)[1], (p)[2], (p)[3]})
#else
#define WW_LD4(p) (*reinterpret_cast<const float4*>(__builtin_assume_aligned((p), 16)))
#endif
"""

_PROJECT = _VEC + """
const int F = src.shape[0], V = src.shape[1];
const int V0 = tb.dmaps.shape[0], P = tb.rt.shape[1];
float* __restrict__ Es = &es.data(wp::tile_coord(0));
float* __restrict__ Rs = &rs.data(wp::tile_coord(0));
const float* __restrict__ S = reinterpret_cast<const float*>(src.data);
const float* __restrict__ N0 = reinterpret_cast<const float*>(tb.s0.data);
const float* __restrict__ RT = tb.rt.data;
const int f0 = block * PFB, k0 = rows * PKP;
const int tn = lane & 15, tm = lane >> 4;           // the 8 x 12 block of R E this thread sums
const int lf = lane >> 2, lq = lane & 3;            // loads E: frame lf, vertices VPT lq .. VPT lq + VPT - 1
const int lr = (lane * RPT) / PKP, lc = (lane * RPT) % PKP;   // loads R^T: row lr, columns lc .. lc + RPT - 1
const long long fs = (long long)(f0 + lf < F ? f0 + lf : F - 1) * 3 * V;   // past the end: the last frame
float acc[8][12];
#pragma unroll
for (int i = 0; i < 8; ++i)
#pragma unroll
    for (int j = 0; j < 12; ++j) acc[i][j] = 0.0f;
float ev[3 * VPT], rv[RPT];
const int all_chunks = (V + PBK - 1) / PBK;
const int c_begin = (int)((long long)split * all_chunks / splits);
const int chunks = (int)((long long)(split + 1) * all_chunks / splits) - c_begin;
auto load = [&](int c) {
    c += c_begin;
    const int vb = c * PBK;
#pragma unroll
    for (int i = 0; i < VPT; ++i) {
        const int v = vb + VPT * lq + i;
#pragma unroll
        for (int d = 0; d < 3; ++d) ev[3 * i + d] = v < V ? S[fs + 3 * v + d] - N0[3 * v + d] : 0.0f;
    }
    const int v = vb + lr;
#pragma unroll
    for (int j = 0; j < RPT; ++j) rv[j] = v < V ? RT[(long long)v * P + k0 + lc + j] : 0.0f;
};
auto store = [&](int b) {
    float* E = Es + b * PBK * PNS;
    float* R = Rs + b * PBK * PKP;
#pragma unroll
    for (int i = 0; i < VPT; ++i)
#pragma unroll
        for (int d = 0; d < 3; ++d) E[(VPT * lq + i) * PNS + 3 * lf + d] = ev[3 * i + d];
#pragma unroll
    for (int j = 0; j < RPT; ++j) R[lr * PKP + lc + j] = rv[j];
};
if (chunks > 0) {
    load(0);
    store(0);
}
WP_TILE_SYNC();
// rows past the base are zeros of R^T: a warp whose rows all lie there loads and stores, but skips the products
const bool active = k0 + 8 * tm < V0;
for (int c = 0; c < chunks; ++c) {
    const int b = c & 1;
    if (c + 1 < chunks) load(c + 1);                 // in flight while this chunk is multiplied
    const float* E = Es + b * PBK * PNS + 12 * tn;
    const float* R = Rs + b * PBK * PKP + 8 * tm;
    if (active) {
        // software-pipelined: vertex v + 1's operands are read from shared memory before vertex v's products
        float4 a0 = WW_LD4(R), a1 = WW_LD4(R + 4);
        float4 x0 = WW_LD4(E), x1 = WW_LD4(E + 4), x2 = WW_LD4(E + 8);
#pragma unroll
        for (int v = 0; v < PBK; ++v) {
            const float a[8] = {a0.x, a0.y, a0.z, a0.w, a1.x, a1.y, a1.z, a1.w};
            const float x[12] = {x0.x, x0.y, x0.z, x0.w, x1.x, x1.y, x1.z, x1.w, x2.x, x2.y, x2.z, x2.w};
            if (v + 1 < PBK) {
                a0 = WW_LD4(R + (v + 1) * PKP);
                a1 = WW_LD4(R + (v + 1) * PKP + 4);
                x0 = WW_LD4(E + (v + 1) * PNS);
                x1 = WW_LD4(E + (v + 1) * PNS + 4);
                x2 = WW_LD4(E + (v + 1) * PNS + 8);
            }
#pragma unroll
            for (int i = 0; i < 8; ++i)
#pragma unroll
                for (int j = 0; j < 12; ++j) acc[i][j] += a[i] * x[j];
        }
    }
    if (c + 1 < chunks) store(b ^ 1);                // the other buffer: every thread is past its reads
    WP_TILE_SYNC();
}
wp::vec3* __restrict__ out = dst.data + (long long)split * F * V0;     // this split's partial sums
#pragma unroll
for (int i = 0; i < 8; ++i) {
    const int k = k0 + 8 * tm + i;
    if (k >= V0) continue;
#pragma unroll
    for (int r = 0; r < 4; ++r) {
        const int f = f0 + 4 * tn + r;
        if (f >= F) continue;
        out[(long long)f * V0 + k] = wp::vec3(acc[i][3 * r], acc[i][3 * r + 1], acc[i][3 * r + 2]);
    }
}
"""

_CORRECT = _VEC + """
const int F = src.shape[0], V = src.shape[1], V0 = coarse.shape[1];
float* __restrict__ D = &cs.data(wp::tile_coord(0));
const int f0 = block * CFB;
for (int t = lane; t < CFB * V0; t += bd) {          // the block's C rows: the splits' sums, mapped
    const int f = t / V0, k = t - f * V0;
    float x = 0.0f, y = 0.0f, z = 0.0f;
    if (f0 + f < F) {
        for (int sp = 0; sp < splits; ++sp) {
            const wp::vec3 c = coarse.data[((long long)sp * F + f0 + f) * V0 + k];
            x += c.c[0];
            y += c.c[1];
            z += c.c[2];
        }
    }
    const wp::vec3 m = wp::mul(tb.dmaps.data[k], wp::vec3(x, y, z));
    float* q = D + k * CDS + 3 * f;
    q[0] = m.c[0];
    q[1] = m.c[1];
    q[2] = m.c[2];
}
WP_TILE_SYNC();
const int* __restrict__ off = tb.b_off.data;
const int* __restrict__ bu = tb.b_u.data;
const float* __restrict__ uw = tb.b_uw.data;
const wp::vec3* __restrict__ S = src.data;
wp::vec3* __restrict__ T = dst.data;
const int l = lane & 31, w = lane >> 5, warps = bd >> 5;
const int g = w & 3;                                 // frames 8 g .. 8 g + 7 of the block
const int phases = warps >> 2;                       // warps per frame group
const int slices = (V + 31) / 32;
const int s_begin = (int)((long long)part * slices / parts), s_end = (int)((long long)(part + 1) * slices / parts);
for (int s = s_begin + (w >> 2); s < s_end; s += phases) {
    const int v = s * 32 + l;
    float acc[24];
#pragma unroll
    for (int i = 0; i < 24; ++i) acc[i] = 0.0f;
    // entries in fours (the tables pad each slice's union so): four weight loads in flight at once
    for (int e = off[s]; e < off[s + 1]; e += 4) {
        const float wq[4] = {uw[32 * e + l], uw[32 * e + 32 + l], uw[32 * e + 64 + l], uw[32 * e + 96 + l]};
        const int uq[4] = {bu[e], bu[e + 1], bu[e + 2], bu[e + 3]};
#pragma unroll
        for (int h = 0; h < 4; ++h) {
            const float wt = wq[h];
            const float* q = D + uq[h] * CDS + 24 * g;     // one address for the whole warp: a broadcast
#pragma unroll
            for (int i = 0; i < 6; ++i) {
                const float4 y = WW_LD4(q + 4 * i);
                acc[4 * i] += wt * y.x;
                acc[4 * i + 1] += wt * y.y;
                acc[4 * i + 2] += wt * y.z;
                acc[4 * i + 3] += wt * y.w;
            }
        }
    }
    if (v < V) {
        const wp::vec3 t0 = tb.t0.data[v], s0 = tb.s0.data[v];
#pragma unroll
        for (int r = 0; r < 8; ++r) {
            const int f = f0 + 8 * g + r;
            if (f < F) {
                const long long at = (long long)f * V + v;
                const wp::vec3 x = S[at];
                T[at] = wp::vec3(t0.c[0] + (x.c[0] - s0.c[0]) + acc[3 * r],
                                 t0.c[1] + (x.c[1] - s0.c[1]) + acc[3 * r + 1],
                                 t0.c[2] + (x.c[2] - s0.c[2]) + acc[3 * r + 2]);
            }
        }
    }
}
"""


def _snippet(text: str, **constants) -> str:
    for name, value in constants.items():
        text = text.replace(name, str(value))
    return text


def _correct_block(capacity: int):
    @wp.func_native(_snippet(_CORRECT, CFB=CORRECT_FRAMES, CDS=_CORRECT_STRIDE))
    def correct_block(cs: wp.tile(dtype=wp.float32, shape=(capacity * _CORRECT_STRIDE,)),
                      src: wp.array2d(dtype=wp.vec3), coarse: wp.array2d(dtype=wp.vec3), tb: CoarseTables,
                      dst: wp.array2d(dtype=wp.vec3), splits: int, block: int, part: int, parts: int, lane: int,
                      bd: int):
        """One block of the correction (a multiple of 128 lanes; at most ``capacity`` base vertices)."""
        ...

    return correct_block


def _make_project(chunk: int):
    """The tiled projection kernel with ``chunk`` fine vertices per shared-memory chunk (a multiple of 4)."""
    e_words = 2 * chunk * _PROJECT_STRIDE
    r_words = 2 * chunk * PROJECT_ROWS
    snippet = _snippet(_PROJECT, PFB=PROJECT_FRAMES, PBK=chunk, PNS=_PROJECT_STRIDE, PKP=PROJECT_ROWS,
                       VPT=chunk // 4, RPT=chunk * PROJECT_ROWS // PROJECT_THREADS)

    @wp.func_native(snippet)
    def project_block(es: wp.tile(dtype=wp.float32, shape=(e_words,)), rs: wp.tile(dtype=wp.float32, shape=(r_words,)),
                      src: wp.array2d(dtype=wp.vec3), tb: CoarseTables, dst: wp.array2d(dtype=wp.vec3),
                      block: int, rows: int, split: int, splits: int, lane: int):
        """One block of the projection (PROJECT_THREADS lanes): the partial sums of split ``split``."""
        ...

    e_const, r_const = wp.constant(e_words), wp.constant(r_words)

    def project_tiled(src: wp.array2d(dtype=wp.vec3), tb: CoarseTables, dst: wp.array2d(dtype=wp.vec3), splits: int):
        block, rows, split, lane = wp.tid()
        es = wp.tile_zeros(shape=e_const, dtype=wp.float32, storage="shared")
        rs = wp.tile_zeros(shape=r_const, dtype=wp.float32, storage="shared")
        project_block(es, rs, src, tb, dst, block, rows, split, splits, lane)

    return wp.kernel(project_tiled, name=f"coarse_project_k{chunk}", module="unique", enable_backward=False)


_PROJECT_KERNELS = {}


# Base vertices a correction block's shared rows hold (compiled when first launched).
CORRECT_CAPACITIES = (128, 256, 512)


def _make_correct(capacity: int):
    block_fn = _correct_block(capacity)
    cap = wp.constant(capacity * _CORRECT_STRIDE)

    def correct_tiled(src: wp.array2d(dtype=wp.vec3), coarse: wp.array2d(dtype=wp.vec3), tb: CoarseTables,
                      dst: wp.array2d(dtype=wp.vec3), splits: int, parts: int):
        block, part, lane = wp.tid()
        cs = wp.tile_zeros(shape=cap, dtype=wp.float32, storage="shared")
        block_fn(cs, src, coarse, tb, dst, splits, block, part, parts, lane, wp.block_dim())

    return wp.kernel(correct_tiled, name=f"coarse_correct_c{capacity}", module="unique", enable_backward=False)


_CORRECT_KERNELS = {}


def correct_kernel(v0: int) -> wp.Kernel:
    """The tiled correction for ``v0`` base vertices: ``wp.launch_tiled(kernel, dim=[ceil(F /
    CORRECT_FRAMES), parts], inputs=[src, coarse, tables, dst, splits, parts], block_dim=CORRECT_THREADS)``:
    ``coarse`` the projection's unmapped partial sums (``splits`` x F, V_0), which each block adds and maps
    by ``M - I`` for its frames; ``parts`` splits the fine vertices' slices between blocks of the same
    frames."""
    caps = [c for c in CORRECT_CAPACITIES if c >= v0]
    if not caps:
        raise ValueError(f"the coarse form holds at most {CORRECT_CAPACITIES[-1]} base vertices, got {v0}")
    if caps[0] not in _CORRECT_KERNELS:
        _CORRECT_KERNELS[caps[0]] = _make_correct(caps[0])
    return _CORRECT_KERNELS[caps[0]]


def project_kernel(chunk: int = PROJECT_CHUNK) -> wp.Kernel:
    """The tiled projection, unmapped: ``dst`` (splits x F, V_0) gets in rows ``s F .. (s + 1) F`` the sums
    of ``R E`` over the fine vertices of split ``s`` (consecutive ranges of chunks), so that a small
    batch still fills the device. ``wp.launch_tiled(kernel, dim=[ceil(F / PROJECT_FRAMES), ceil(V_0 /
    PROJECT_ROWS), splits], inputs=[src, tables, dst, splits], block_dim=PROJECT_THREADS)``;
    :func:`correct_kernel` adds the splits and applies ``M - I``. ``chunk``: fine vertices per
    shared-memory chunk, 8, 16 (default) or 32 (compiled when first launched)."""
    if chunk not in (8, 16, 32):
        raise ValueError(f"chunk must be 8, 16 or 32, got {chunk!r}")
    if chunk not in _PROJECT_KERNELS:
        _PROJECT_KERNELS[chunk] = _make_project(chunk)
    return _PROJECT_KERNELS[chunk]
