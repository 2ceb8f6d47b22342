"""The report beside the layer stage (:func:`anatoface.reconstruct.runner._report_beside_layers`): its stages,
progress and errors are those of running them one after the other."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from anatoface.errors import InputError
from anatoface.reconstruct import StageTimer, runner


def _fake_layers(monkeypatch, fail: Exception | None = None, seen: list | None = None):
    def adapt_layers(base, fitted, T, timer):
        timer.start("layers")
        if seen is not None:
            seen.append(threading.current_thread() is threading.main_thread())
        if fail is not None:
            raise fail
        timer.stop("layers", shown=True)
        return {"skull_vertices": fitted * 2.0}

    monkeypatch.setattr(runner, "adapt_layers", adapt_layers)


def test_stages_in_order_and_progress_in_the_main_thread(monkeypatch):
    calls, seen = [], []
    _fake_layers(monkeypatch, seen=seen)
    timer = StageTimer(lambda *a: calls.append(a[:3]))
    timer.stop("relax")
    report_thread = []

    def report():
        report_thread.append(threading.current_thread() is threading.main_thread())
        return "the report"

    out, found = runner._report_beside_layers(report, None, np.ones((2, 3)), None, timer, True)
    assert out == "the report" and np.array_equal(found["skull_vertices"], np.full((2, 3), 2.0))
    assert list(timer.stages) == ["relax", "report", "layers"]
    assert timer.stages["report"]["seconds"] >= 0 and timer.stages["report"]["iterations"] == 0
    assert calls == [("layers", 0, 1), ("layers", 1, 1)]
    assert seen == [True] and report_thread == [False]


def test_without_layers_the_report_alone(monkeypatch):
    _fake_layers(monkeypatch, fail=AssertionError("the layers should not run"))
    timer = StageTimer()
    out, found = runner._report_beside_layers(lambda: 7, None, np.ones((2, 3)), None, timer, False)
    assert (out, found, list(timer.stages)) == (7, {}, ["report"])


def test_an_error_of_the_report_comes_first(monkeypatch):
    _fake_layers(monkeypatch, fail=RuntimeError("layers broke"))

    def report():
        raise InputError("report broke")

    with pytest.raises(InputError, match="^report broke$"):
        runner._report_beside_layers(report, None, np.ones((2, 3)), None, StageTimer(), True)
    _fake_layers(monkeypatch)
    with pytest.raises(InputError, match="^report broke$"):
        runner._report_beside_layers(report, None, np.ones((2, 3)), None, StageTimer(), True)


def test_an_error_of_the_layers_is_raised(monkeypatch):
    _fake_layers(monkeypatch, fail=RuntimeError("layers broke"))
    with pytest.raises(RuntimeError, match="^layers broke$"):
        runner._report_beside_layers(lambda: 1, None, np.ones((2, 3)), None, StageTimer(), True)


def test_reserved_stage_keeps_its_place():
    t = StageTimer()
    before = t.reserve("report")
    t.stop("layers", seconds=2.0)
    t.settle("report", before + 1.5)
    assert list(t.stages) == ["report", "layers"]
    assert t.stages["report"]["seconds"] == pytest.approx(before + 1.5) and t.stages["layers"]["seconds"] == 2.0
