"""The Warp bridge behind :mod:`warpwave.warp_backend` (the public module; import from there).

Data flows one way: ``warpwave.kernels`` (kernel code) <- this package (tables, launches, arrays)
<- :mod:`warpwave.warp_backend` and the pipelines. Modules, lowest first:

- :mod:`.launch`: device choice, launches with arguments by name, the frame-block launch shape.
- :mod:`.tables`: checked float64 operators on the host and their device form, one
  :class:`~warpwave.kernels.lifting.Level` struct per level plus the retarget's
  :class:`~warpwave.kernels.lifting.RetargetTables`.
- :mod:`.schedule`: the one level schedule of the multi-launch kernels (pure Python).
- :mod:`.arrays`: array kinds and the shape and dtype checks shared by the adapters.
- :mod:`.host`, :mod:`.pinned`, :mod:`.device`: one adapter per array kind (NumPy on the cpu device,
  NumPy through pinned buffers on CUDA, warp arrays / DLPack, torch tensors); :mod:`.adapters`
  picks one per call; :mod:`.register` page-locks a caller's NumPy arrays in place for the CUDA one.
- :mod:`.graphs`: the preview's one-frame buffers and CUDA graphs.
- :mod:`.runner`: what the front ends share; :mod:`.wavelets` (``WarpWavelets``,
  ``WarpSubdivision``), :mod:`.fused` (the fused kernel's tables and block shape) and
  :mod:`.retarget` (``WarpRetargetPipeline``).
"""
