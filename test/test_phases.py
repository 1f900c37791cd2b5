"""Flight phases from flags, thrust and height (core phases.py): hand-built sample sequences with known answers."""

import numpy as np
import pytest
from agno_msgs_free_pkg.phases import (
    AIRBORNE,
    DISARMED,
    ON_GROUND,
    flag_phases,
    flight_phase_labels,
    flight_phases,
    phase_at,
    phases_from_labels,
)

W = 10.0  # weight m g (N) of the hand-built cases
NAN = float("nan")


def test_flag_phases_by_hand():
    t = np.arange(7.0)
    phases = flag_phases(t, armed=[0, 0, 1, 1, 1, 1, 0], landed=[1, 1, 1, 0, 0, 1, 1])
    assert phases == ((0.0, 2.0, DISARMED), (2.0, 3.0, ON_GROUND), (3.0, 5.0, AIRBORNE), (5.0, 6.0, ON_GROUND),
                      (6.0, 7.0, DISARMED))  # the last ends one step after the last sample


def test_flag_phases_without_land_detector_label_only_disarmed():
    phases = flag_phases(np.arange(4.0), armed=[0, 1, 1, 0], landed=None)
    assert phases == ((0.0, 1.0, DISARMED), (3.0, 4.0, DISARMED))


def test_spool_up_is_on_ground_although_the_detector_says_airborne():
    # PX4 says "not landed" when the take-off is commanded; the thrust reaches 0.9 W only at t = 4.
    t = np.arange(8.0)
    thrust = [0, 0, 3, 6, 9, 10, 10, 10]
    landed = [1, 1, 0, 0, 0, 0, 0, 0]
    labels = flight_phase_labels(t, np.ones(8), landed, np.zeros(8), thrust, W)
    assert labels.tolist() == [ON_GROUND] * 4 + [AIRBORNE] * 4
    assert flag_phases(t, np.ones(8), landed) == ((0.0, 2.0, ON_GROUND), (2.0, 8.0, AIRBORNE))


def test_touchdown_from_thrust_and_height_before_the_detector():
    # take-off, descent at hover thrust, touchdown: the thrust drops below 0.75 W at t = 5; "landed" comes at t = 8
    t = np.arange(10.0)
    height = [0.0, 0.5, 2.0, 1.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    thrust = [0, 10, 10, 10, 9.5, 7, 5, 3, 2, 2]
    landed = [1, 0, 0, 0, 0, 0, 0, 0, 1, 1]
    labels = flight_phase_labels(t, np.ones(10), landed, height, thrust, W)
    assert labels.tolist() == [ON_GROUND] + [AIRBORNE] * 4 + [ON_GROUND] * 5
    # the same low thrust far above the ground (a fast descent) stays airborne: not at ground level, no evidence
    high = flight_phase_labels(t, np.ones(10), [1] + [0] * 9, [0.0] + [30.0] * 9, thrust, W)
    assert high.tolist() == [ON_GROUND] + [AIRBORNE] * 9


def test_log_started_in_flight():
    # armed and "not landed" at the first sample: airborne at once; the ground level is unknown until evidence
    labels = flight_phase_labels(np.arange(5.0), np.ones(5), [0, 0, 0, 1, 1], [5, 5, 0, 0, 0], np.full(5, NAN), W)
    assert labels.tolist() == [AIRBORNE] * 3 + [ON_GROUND] * 2


def test_ground_evidence_ends_a_flight_only_without_lift():
    t = np.arange(5.0)
    armed, height = np.ones(5), np.full(5, 5.0)
    thrust = [10, 10, 10, 8, 8]  # 8 N: below lift (9 N), above ground_thrust (7.5 N)
    evidence = [0, 0, 1, 1, 0]   # a ground_contact while still lifting is ignored
    labels = flight_phase_labels(t, armed, evidence, height, thrust, W)
    assert labels.tolist() == [AIRBORNE] * 3 + [ON_GROUND] * 2


def test_height_lifts_off_without_thrust_but_not_against_ground_evidence():
    t = np.arange(6.0)
    height = [0.0, 0.0, 0.5, 1.5, 1.5, 1.5]
    # thrust unknown (NaN): no thrust evidence either way
    labels = flight_phase_labels(t, np.ones(6), None, height, np.full(6, NAN), W)
    assert labels.tolist() == [ON_GROUND] * 3 + [AIRBORNE] * 3  # 1.5 m > 0 + 1.0 m margin
    # a barometric drift of 1.5 m while the detector says landed is not a take-off
    drift = flight_phase_labels(t, np.ones(6), np.ones(6), height, np.zeros(6), W)
    assert drift.tolist() == [ON_GROUND] * 6


def test_ground_level_is_retaken_at_touchdown():
    # take off at 0 m, land on a 3 m roof (thrust cut within the 3.5 m margin), then read 4 m there (a drift):
    # against the roof it is 1 m, within the margin; against the arming ground (0 m) it would be a take-off
    height = [0.0, 2.0, 5.0, 3.0, 3.0, 4.0, 4.0]
    thrust = [10, 10, 10, 5, 1, 1, 1]
    labels = flight_phase_labels(np.arange(7.0), np.ones(7), None, height, thrust, W, height_margin=3.5)
    assert labels.tolist() == [AIRBORNE] * 3 + [ON_GROUND] * 4


def test_disarming_and_rearming_restart_on_the_ground():
    t = np.arange(6.0)
    labels = flight_phase_labels(t, [1, 1, 0, 1, 1, NAN], [1, 0, 1, 1, 1, 1], np.zeros(6), [0, 10, 0, 0, 10, 10], W)
    assert labels.tolist() == [ON_GROUND, AIRBORNE, DISARMED, ON_GROUND, AIRBORNE, ""]  # NaN armed: unknown


def test_flight_phases_segments_and_phase_at_round_trip():
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    phases = flight_phases(t, [0, 1, 1, 1, 1, 1], [1, 1, 1, 0, 0, 0], np.zeros(6), [0, 0, 0, 10, 10, 10], W)
    assert phases == ((0.0, 0.5, DISARMED), (0.5, 1.5, ON_GROUND), (1.5, 3.0, AIRBORNE))
    assert phase_at(phases, t).tolist() == [DISARMED, ON_GROUND, ON_GROUND, AIRBORNE, AIRBORNE, AIRBORNE]
    # [start, end): a boundary belongs to the later phase; outside every phase: ""
    assert phase_at(phases, [-0.1, 0.5, 1.4999, 2.99, 3.0, NAN]).tolist() == ["", ON_GROUND, ON_GROUND, AIRBORNE,
                                                                             "", ""]
    assert phase_at((), [1.0]).tolist() == [""]


def test_phases_from_labels_drops_zero_length_runs_and_gaps():
    t = np.array([0.0, 1.0, 1.0, 2.0, 3.0, 4.0])
    labels = [DISARMED, ON_GROUND, DISARMED, DISARMED, "", AIRBORNE]
    # the on_ground run at the repeated stamp 1.0 has no duration: dropped, disarmed rejoined; "" is in no phase
    assert phases_from_labels(t, labels) == ((0.0, 3.0, DISARMED), (4.0, 5.0, AIRBORNE))
    assert phases_from_labels([2.0], [AIRBORNE]) == ((2.0, 3.0, AIRBORNE),)


@pytest.mark.parametrize("kwargs, text", [
    ({"airborne_thrust": 0.0}, "airborne_thrust must be in [0.1, 2]"),
    ({"ground_thrust": 0.95}, "ground_thrust 0.95 must be <= airborne_thrust 0.9"),
    ({"height_margin": -1.0}, "height_margin must be in [0.01, 100] m"),
    ({"weight": 0.0}, "weight must be in"),
])
def test_thresholds_are_validated(kwargs, text):
    args = {"t": np.arange(3.0), "armed": np.ones(3), "landed": None, "height": np.zeros(3), "thrust": np.zeros(3),
            "weight": W}
    args.update(kwargs)
    with pytest.raises(ValueError, match=text.replace("[", r"\[").replace("]", r"\]")):
        flight_phases(**args)


def test_bad_times_and_shapes_are_named():
    with pytest.raises(ValueError, match=r"t must be non-decreasing, t\[2\] = 0.5 s < t\[1\] = 1.0 s"):
        flag_phases([0.0, 1.0, 0.5], [1, 1, 1], None)
    with pytest.raises(ValueError, match=r"t\[1\] = nan is not finite"):
        flag_phases([0.0, NAN], [1, 1], None)
    with pytest.raises(ValueError, match=r"thrust must have one value per sample, shape \(3,\), got \(2,\)"):
        flight_phases(np.arange(3.0), np.ones(3), None, np.zeros(3), np.zeros(2), W)
    with pytest.raises(ValueError, match="phases must be ordered"):
        phase_at(((1.0, 2.0, AIRBORNE), (0.0, 1.0, DISARMED)), [0.5])
