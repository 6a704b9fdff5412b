"""TensorBoard event files of a group's runs (`--logger tensorboard`): after each chunk the scalars of
that chunk's metrics.jsonl line, and after the evaluation its metrics (under eval/, per alpha for an
alpha-input method) and its figures as images; one writer per run, in the run's tb/ folder
(`rundir.RunPaths.tensorboard`). tensorboardX writes them (no TensorFlow)."""
from __future__ import annotations

import math
import os
from typing import Any, Sequence

from hasd_jax.errors import ConfigError
from hasd_jax.rundir import RunPaths

LOGGERS = ("jsonl", "tensorboard")
FIGURES = ("skills", "curves", "probe")  # the evaluation's plots/<name>.png, where present


def check_logger(name: str) -> None:
    """One ConfigError for a logger that is not known, or tensorboard without tensorboardX."""
    if name not in LOGGERS:
        raise ConfigError(f"unknown logger {name!r}; choose from {', '.join(LOGGERS)}")
    if name == "tensorboard":
        try:
            import tensorboardX  # noqa: F401
        except ImportError:
            raise ConfigError("--logger tensorboard needs tensorboardX: pip install -e '.[tensorboard]'") from None


def scalars(rec: dict) -> dict[str, float]:
    """The finite numbers of a metrics line but its step (bools and strings are no scalars; a NaN marks a
    chunk without that quantity, e.g. a loss before the first update, and is left out)."""
    return {k: float(v) for k, v in rec.items()
            if k != "step" and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}


class Writers:
    """One tensorboardX SummaryWriter per run, opened on first use."""

    def __init__(self, runs: Sequence[RunPaths]):
        self.runs = list(runs)
        self._open: dict[int, Any] = {}

    def writer(self, i: int) -> Any:
        if i not in self._open:
            from tensorboardX import SummaryWriter

            self._open[i] = SummaryWriter(self.runs[i].tensorboard)
        return self._open[i]

    def scalars(self, i: int, rec: dict) -> None:
        """A metrics.jsonl line as scalars at its step (env steps)."""
        w, step = self.writer(i), int(rec["step"])
        for k, v in scalars(rec).items():
            w.add_scalar(k, v, step)

    def figures(self, i: int, step: int, names: Sequence[str] = FIGURES) -> list[str]:
        """The run's plots/<name>.png that exist, as images at `step`; returns the names written."""
        import matplotlib.image

        done = []
        for name in names:
            path = self.runs[i].plot(name)
            if os.path.isfile(path):
                pixels = matplotlib.image.imread(path)[..., :3]  # RGB floats in [0, 1]
                self.writer(i).add_image(name, pixels, step, dataformats="HWC")
                done.append(name)
        return done

    def flush(self) -> None:
        for w in self._open.values():
            w.flush()

    def close(self) -> None:
        for w in self._open.values():
            w.close()
        self._open.clear()


EVAL_SCALARS = ("coverage", "coverage_norm", "alignment", "alignment_norm", "hazard_rate", "skills_in_hazard",
                "rpsi_pair_agreement", "rpsi_return_corr", "probe_headings", "probe_hazard_share")


def eval_scalars(metrics: dict) -> dict[str, float]:
    """An evaluation's numbers as TensorBoard tags: eval/<key>, and eval/alpha=<a>/<key> per alpha."""
    out = {f"eval/{k}": float(metrics[k]) for k in EVAL_SCALARS if isinstance(metrics.get(k), (int, float))}
    for a, pm in (metrics.get("per_alpha") or {}).items():
        out.update({f"eval/alpha={a}/{k}": float(pm[k]) for k in EVAL_SCALARS if isinstance(pm.get(k), (int, float))})
    return {k: v for k, v in out.items() if math.isfinite(v)}


def write_evaluation(runs: Sequence[RunPaths], results: dict[str, dict], step: int) -> None:
    """Each run's evaluation in its tb/ at `step`: its metrics as eval/ scalars and its figures
    (`FIGURES`, where present) as images. `results` is `evaluate.evaluate_group`'s, by run name."""
    writers = Writers(runs)
    for i, run in enumerate(writers.runs):
        for tag, value in eval_scalars(results.get(run.name, {})).items():
            writers.writer(i).add_scalar(tag, value, step)
        writers.figures(i, step)
    writers.close()
