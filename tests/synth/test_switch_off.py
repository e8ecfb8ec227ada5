"""Error-budget switches: each perturbation set to its ideal value, every other draw unchanged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vibeact.synth.world import CLONE_SOLIMP, CLONE_SOLREF, PERTURBATIONS, PhysicsParams, SensorParams, switch_off


def _sampled(kind: str = "fixed-object"):
    return (PhysicsParams.sample(np.random.default_rng(1), kind), SensorParams.sample(np.random.default_rng(2), kind))


def _changed(a, b) -> set[str]:
    return {f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)}


@pytest.mark.parametrize(("source", "physics", "sensors"), [
    ("calibration", set(), {"calibration_error"}),
    ("mocap", set(), {"mocap_pos_noise", "mocap_rot_noise", "mocap_dropout"}),
    ("pads", {"pad_solref", "pad_solimp"}, set()),
    ("servo", {"kp_scale", "arm_gravcomp", "arm_lag_s", "hand_lag_s", "arm_target_noise", "hand_target_noise"},
     set()),
    ("encoder", set(), {"arm_pos_noise", "vel_noise", "hand_ticks_per_rev"}),
    ("jitter", set(), {"robot_time_jitter_s"}),
    ("audio_clock", set(), {"audio_offset_s", "audio_drift_ppm"}),
])
def test_each_switch_touches_only_its_fields(source, physics, sensors):
    ph, se = _sampled()
    ph2, se2 = switch_off(ph, se, (source,))
    assert _changed(ph, ph2) == physics and _changed(se, se2) == sensors
    assert ph == _sampled()[0] and se == _sampled()[1]  # the inputs are not modified


def test_switched_off_values_are_ideal():
    ph, se = switch_off(*_sampled(), tuple(PERTURBATIONS))
    assert se.calibration_error["surface_rig"] == [0.0] * 6
    assert (ph.pad_solref, ph.pad_solimp) == (list(CLONE_SOLREF), list(CLONE_SOLIMP))
    assert ph.kp_scale == [1.0] * 23 and ph.arm_gravcomp == 1.0 and ph.arm_lag_s == ph.hand_lag_s == 0.0
    assert se.hand_ticks_per_rev == 0 and se.robot_time_jitter_s == 0.0 and se.audio_offset_s == 0.0


def test_unknown_switch_is_refused():
    with pytest.raises(ValueError, match="friction"):
        switch_off(*_sampled(), ("friction",))
