"""The one stage timer of a reconstruction: each stage's seconds and figures, in order."""

from __future__ import annotations

import time
from typing import Any

from ..skin.fit import FitResult, Progress


class StageTimer:
    """Records the stages of one fit in order: ``{"iterations": int, "seconds": float, ...}`` each.

    A stage's time runs from the end of the previous one (or from the timer's start) to its
    :meth:`stop`; a stage that timed itself (the skin fit's stages, the tangential relaxation)
    passes its own ``seconds``. :meth:`start` tells ``progress`` a one-step stage began.

    Parameters
    ----------
    progress : callable, optional
        ``progress(stage, iteration, cap, info)``.

    Examples
    --------
    >>> t = StageTimer()
    >>> t.stop("index")
    >>> t.stop("align", iterations=7)
    >>> list(t.stages), t.stages["align"]["iterations"], t.stages["align"]["seconds"] >= 0
    (['index', 'align'], 7, True)
    """

    def __init__(self, progress: Progress | None = None) -> None:
        self.progress = progress
        self.stages: dict[str, dict] = {}
        self._start = self._last = time.perf_counter()

    def start(self, name: str) -> None:
        """A one-step stage ``name`` begins now (its progress bar at 0 of 1)."""
        self._last = time.perf_counter()
        if self.progress is not None:
            self.progress(name, 0, 1, {})

    def stop(self, name: str, *, iterations: int = 0, seconds: float | None = None, shown: bool = False,
             **figures: Any) -> None:
        """Stage ``name`` ended now; ``shown``: it was :meth:`start`-ed (its bar goes to 1 of 1)."""
        now = time.perf_counter()
        self.stages[name] = {"iterations": int(iterations), "seconds": now - self._last if seconds is None else seconds,
                             **figures}
        self._last = now
        if shown and self.progress is not None:
            self.progress(name, 1, 1, {})

    def fitted(self, res: FitResult) -> None:
        """The skin fit's stages (:func:`anatoface.skin.fit_skin`, each timed by itself)."""
        for s in res.stages:
            self.stages[s.name] = {"iterations": s.iterations, "steps": s.steps, "seconds": s.seconds,
                                   "converged": s.converged, "residual_mm": s.residual_mm}
        self._last = time.perf_counter()

    @property
    def seconds(self) -> float:
        """Seconds since the timer started."""
        return time.perf_counter() - self._start
