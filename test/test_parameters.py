"""Tests of EstimatorParameters: defaults, validation, replace(), descriptor metadata."""

from __future__ import annotations

import dataclasses
import math

import pytest

from attitude_estimator.core.parameters import STANDARD_GRAVITY, EstimatorParameters


def test_defaults_are_valid_and_documented() -> None:
    p = EstimatorParameters()
    assert p.use_ekf is True
    assert p.integrator == "exponential" and p.world_frame == "enu"
    assert p.max_accel == pytest.approx(16 * STANDARD_GRAVITY) and p.max_rate == 35.0
    assert 0.0 < p.max_dt <= 0.1 and p.time_jump_threshold >= 0.5
    # an IMU at 200–1000 Hz must never look like a gap, and corrections must fit in
    assert p.max_dt > 1.0 / 200.0 and p.correction_rate <= 200.0
    for f in dataclasses.fields(p):
        meta = f.metadata
        assert set(meta) >= {"description", "unit", "min", "max", "choices"}, f.name
        assert len(meta["description"]) > 10, f.name
        if isinstance(f.default, float):
            assert meta["min"] <= f.default <= meta["max"], f.name


def test_metadata_covers_every_field() -> None:
    names = [f.name for f in dataclasses.fields(EstimatorParameters)]
    meta = EstimatorParameters.field_metadata()
    assert list(meta) == names
    assert meta["max_dt"]["unit"] == "s" and "gap" in meta["max_dt"]["description"]
    assert meta["max_dt"]["min"] < EstimatorParameters().max_dt < meta["max_dt"]["max"]
    assert meta["world_frame"]["choices"] == ("enu", "ned")
    assert meta["integrator"]["choices"] == ("exponential", "first_order")
    assert meta["gyro_noise_density"]["default"] == EstimatorParameters().gyro_noise_density


def test_frozen() -> None:
    p = EstimatorParameters()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.max_dt = 1.0  # type: ignore[misc]


def test_replace_returns_a_validated_copy() -> None:
    p = EstimatorParameters()
    q = p.replace(use_ekf=False, world_frame="ned", max_dt=0.05)
    assert (q.use_ekf, q.world_frame, q.max_dt) == (False, "ned", 0.05)
    assert p.use_ekf is True and p.world_frame == "enu"  # original untouched
    assert p.replace() == p
    with pytest.raises(ValueError, match="unknown parameter"):
        p.replace(max_dtt=0.1)


@pytest.mark.parametrize(("changes", "reason"), [
    ({"max_dt": -0.1}, "max_dt"),
    ({"max_dt": 0.0}, "max_dt"),
    ({"max_dt": math.nan}, "finite"),
    ({"gyro_noise_density": math.inf}, "finite"),
    ({"max_rate": 1e6}, "max_rate"),
    ({"accel_lowpass_tau": -1.0}, "accel_lowpass_tau"),
    ({"world_frame": "nwu"}, "world_frame"),
    ({"integrator": "rk4"}, "integrator"),
    ({"use_ekf": 1}, "bool"),
    ({"max_dt": True}, "number"),
    ({"max_dt": "0.1"}, "number"),
    ({"min_accel": 40.0, "max_accel": 30.0}, "min_accel"),
])
def test_invalid_values_raise_with_a_reason(changes: dict, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        EstimatorParameters(**changes)
    with pytest.raises(ValueError, match=reason):
        EstimatorParameters().replace(**changes)


def test_integers_are_accepted_for_float_fields() -> None:
    assert EstimatorParameters(time_jump_threshold=2).time_jump_threshold == 2
