"""SB3 callbacks: alignment metrics per finished episode into TensorBoard, and a progress
bar that stays quiet when the output is not a terminal."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from alignenv.progress import progress_bar


class AlignmentMetricsCallback(BaseCallback):
    """Logs, per finished episode: final true misalignment, filter 1-sigma, Lipton
    reference and the ratio achieved / reference (means over the episodes finished since
    the last log)."""

    def __init__(self) -> None:
        super().__init__()
        self._buf: dict[str, list[float]] = {}

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        infos = self.locals.get("infos", [])
        if dones is None:
            return True
        for done, info in zip(dones, infos, strict=False):
            if not done or "misalignment" not in info:
                continue
            ref = max(float(info["lipton_reference"]), 1e-12)
            vals = {
                "alignment/final_misalignment_mrad": 1e3 * float(info["misalignment"]),
                "alignment/final_sigma_mrad": 1e3 * float(info["misalignment_sigma"]),
                "alignment/lipton_reference_mrad": 1e3 * ref,
                "alignment/ratio_to_lipton": float(info["misalignment"]) / ref,
                "alignment/terminated": float("termination_reason" in info),
            }
            for k, v in vals.items():
                self._buf.setdefault(k, []).append(v)
        return True

    def _on_rollout_end(self) -> None:
        for k, v in self._buf.items():
            if v:
                self.logger.record(k, float(np.mean(v)))
        self._buf = {}


class ProgressCallback(BaseCallback):
    """A progress bar over the agent steps of ``model.learn`` (instead of SB3's
    ``progress_bar=True``): :func:`alignenv.progress.progress_bar`, i.e. tqdm on a
    terminal and a plain line at most every 10 s in a log file or pipe."""

    def __init__(self, total: int, desc: str = "training") -> None:
        super().__init__()
        self._total, self._desc = int(total), desc
        self._bar: Any = None
        self._start = 0

    def _on_training_start(self) -> None:
        self._start = int(self.num_timesteps)
        self._bar = progress_bar(total=self._total, desc=self._desc, unit="step",
                                 leave=True)

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(int(self.num_timesteps) - self._start - self._bar.n)
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
