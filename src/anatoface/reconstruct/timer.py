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
    A stage that runs beside others (the report beside the layers, in a thread) keeps its place
    with :meth:`reserve` and gets its own ``seconds`` with :meth:`settle`: the times of concurrent stages
    overlap, so they may add up to more than :attr:`seconds`.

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

    def reserve(self, name: str) -> float:
        """Stage ``name`` keeps its place in :attr:`stages` now; it runs beside the next ones.

        Returns the seconds since the previous stage ended (the part of ``name`` that ran before),
        and lets the next stage start now. :meth:`settle` gives it its whole ``seconds`` later.
        """
        now = time.perf_counter()
        before, self._last = now - self._last, now
        self.stages[name] = {"iterations": 0, "seconds": before}
        return before

    def settle(self, name: str, seconds: float) -> None:
        """The :meth:`reserve`-d stage ``name`` took ``seconds`` in all; the other stages' times stay as they are."""
        self.stages[name]["seconds"] = float(seconds)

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
