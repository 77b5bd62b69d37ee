"""What the three front ends share: checked arguments, the device tables, the array adapters and the
launch of a level schedule."""
from __future__ import annotations

import warp as wp

from ..checks import check_int
from ..kernels import lifting as K
from .adapters import Adapters
from .launch import available_cores, launch_frames, launch_split_update, resolve_device
from .schedule import INPUT
from .tables import LevelTables, operators, retarget_tables

DEFAULT_MAX_CHUNK_BYTES = 256 << 20
# The update stages' modes in warpwave.kernels.split.update_split.
SPLIT_MODES = {"analysis_update": 0, "analysis_update_map_synthesis": 1, "synthesis_update": 2}


class _Runner:
    """Device, per-level tables, array conversion and chunked launching shared by the front ends.

    prediction, update : per-level N^j (n_j, V_j) and alpha^j (V_j, n_j) (checked, canonical float64
    copies in :attr:`prediction`, :attr:`update`); :attr:`levels` holds their device tables."""

    def __init__(self, prediction, update, device, cpu_threads: int | None, max_chunk_bytes: int,
                 device_chunk_frames: int | None):
        self.device = resolve_device(device)
        self.device_chunk_frames = check_int("device_chunk_frames", device_chunk_frames, 1, none_ok=True)
        self.cpu_threads = check_int("cpu_threads", available_cores() if cpu_threads is None else cpu_threads, 1)
        self.max_chunk_bytes = check_int("max_chunk_bytes", max_chunk_bytes, 1)
        self.sizes, self.prediction, self.update = operators(prediction, update)
        self.levels = [LevelTables(self.prediction[j], self.update[j], self.sizes[j], self.device)
                       for j in range(len(self.prediction))]
        # The plain transform's retarget tables: stand-ins that no launch reads (every flag off).
        self._plain = retarget_tables(self.device)
        self._arrays = Adapters(self.device, self.cpu_threads, self.max_chunk_bytes, self.device_chunk_frames)
        wp.load_module(K, device=self.device)

    # -- sizes ----------------------------------------------------------------------------------------
    @property
    def num_levels(self) -> int:
        return len(self.levels)

    def num_vertices(self, j: int | None = None) -> int:
        return self.sizes[-1 if j is None else j]

    @property
    def _lazy(self) -> list[bool]:
        return [lv.lazy for lv in self.levels]

    # -- launching ------------------------------------------------------------------------------------
    def _launch(self, kernel, frames: int, count: int, record: list | None = None, **named):
        """One 2-D launch over (frame blocks of K.FRAMES_PER_THREAD, count), arguments by name."""
        launch_frames(kernel, frames, count, self.device, record, **named)

    def _apply(self, x, v_in: int, v_out: int, name: str, enqueue, out=None):
        """Run ``enqueue`` over all frames of ``x`` in its own kind (:class:`~.adapters.Adapters`)."""
        return self._arrays.apply(x, v_in, v_out, name, enqueue, out)

    def _run_steps(self, steps, src, dst, rt: K.RetargetTables, record, split: bool = False):
        """Launch a level schedule (:mod:`.schedule`) on frames ``src`` (c, V_n) -> ``dst`` (c, V_n).
        ``split``: one frame on CUDA, the update stages with each row over several lanes
        (:mod:`warpwave.kernels.split`; equal to the plain kernels to float32 rounding)."""
        f = src.shape[0]
        for st in steps:
            lv = self.levels[st.level]
            source = src if st.source == INPUT else dst
            coef = src if st.coefficients == INPUT else dst
            count = lv.n_new if st.over_new_vertices else lv.v_old
            kernel = getattr(K, st.kernel)
            if split and st.kernel in SPLIT_MODES:
                launch_split_update(count, self.device, record, src=source, coef=dst if st.kernel != "synthesis_update"
                                    else coef, dst=dst, lv=lv.table, rt=rt, mode=SPLIT_MODES[st.kernel],
                                    has_neutral=int(st.neutral), add_target=int(st.target))
            elif st.kernel in ("analysis_predict", "analysis_update"):
                self._launch(kernel, f, count, record, src=source, dst=dst, lv=lv.table, rt=rt,
                             has_neutral=int(st.neutral))
            elif st.kernel == "analysis_update_map_synthesis":
                self._launch(kernel, f, count, record, src=source, dst=dst, lv=lv.table, rt=rt,
                             has_neutral=int(st.neutral), add_target=int(st.target))
            elif st.kernel == "synthesis_update":
                self._launch(kernel, f, count, record, old_src=source, coef=coef, dst=dst, lv=lv.table, rt=rt,
                             add_target=int(st.target))
            elif st.kernel == "synthesis_predict":
                self._launch(kernel, f, count, record, coef=coef, dst=dst, lv=lv.table, rt=rt,
                             add_residual=int(st.target))
            else:
                raise ValueError(f"unknown schedule step {st}")
