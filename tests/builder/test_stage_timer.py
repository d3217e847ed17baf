"""builder.pipeline.StageTimer: seconds per finished stage, and the stage a failure is charged to."""

import itertools

import pytest

from builder.pipeline import StageTimer


def _clock(step):
    ticks = itertools.count()
    return lambda: step * next(ticks)


def test_finished_stages_get_their_seconds():
    timer = StageTimer(_clock(0.5))
    assert timer.stage == "load" and timer.timings == {}
    with timer.timed("prepare"):
        pass
    with timer.timed("modal"):
        pass
    assert timer.timings == {"prepare": 0.5, "modal": 0.5}
    assert timer.stage == "modal"


def test_a_failing_stage_is_named_and_not_timed():
    timer = StageTimer(_clock(1.0))
    with timer.timed("prepare"):
        pass
    with pytest.raises(ValueError, match="bad mesh"):
        with timer.timed("tetrahedralize"):
            raise ValueError("bad mesh")
    assert timer.stage == "tetrahedralize"
    assert timer.timings == {"prepare": 1.0}
