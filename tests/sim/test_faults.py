"""Fault schedules: validation names the key, activity windows are half-open."""

import pytest

from cfvision.sim.faults import Fault, FaultSchedule


def test_window_and_params() -> None:
    sched = FaultSchedule.from_list(
        [{"kind": "marker_occluded", "at_s": 2.0, "duration_s": 3.0, "fraction": 0.5}]
    )
    assert sched.active("marker_occluded", 1.99) is None
    fault = sched.active("marker_occluded", 2.0)
    assert fault is not None and fault.param("fraction") == 0.5
    assert sched.active("marker_occluded", 5.0) is None
    assert sched.active("camera_blackout", 3.0) is None


def test_default_param_and_forever() -> None:
    fault = Fault("battery_sag", at_s=1.0)
    assert fault.param("volts") == pytest.approx(0.4)
    assert fault.active_at(1e9)


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ({"kind": "meteor", "at_s": 1}, "faults.kind"),
        ({"kind": "gust", "at_s": -1}, "faults.at_s"),
        ({"kind": "gust", "at_s": 1, "duration_s": 0}, "faults.duration_s"),
        ({"kind": "gust", "at_s": 1, "speed": 2}, "faults.speed"),
        ({"kind": "gust"}, "needs 'kind' and 'at_s'"),
    ],
)
def test_bad_faults_are_refused(item: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FaultSchedule.from_list([item])  # type: ignore[list-item]
