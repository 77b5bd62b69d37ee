"""Warp kernels of warpwave (imported as ``warpwave.kernels``). Kernel code only; it imports only ``warp``.

:mod:`warpwave.kernels.lifting` holds the multi-launch kernels (one stage of one level per launch; one
Warp module, so one compile per machine and device). :mod:`warpwave.kernels.fused` holds the fused
retarget (every stage of a block of frames in one launch; one small Warp module per tile size and
frames per block, compiled when first launched). :mod:`warpwave.kernels.split` holds the update stages of
one frame with each row over several lanes; :mod:`warpwave.kernels.preview` one frame's whole retarget in
one launch over many blocks with grid barriers (the CUDA preview); :mod:`warpwave.kernels.coarse` the retarget
with global details as the identity plus a correction through the base mesh (a dense product onto the base
and a sparse one back, two launches). The bridge that uploads tables and launches them is
:mod:`warpwave.warp_bridge` (public names in :mod:`warpwave.warp_backend`).
"""
