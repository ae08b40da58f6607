"""The factor graph's configuration sections and the dotted-path overrides."""

from __future__ import annotations

import pytest

from inswind.estimators.fgo import (
    BatchConfig,
    FactorGraphConfig,
    GraphConfig,
    LiveConfig,
    NoiseConfig,
    PrelaunchConfig,
    apply_overrides,
    replace_path,
)
from inswind.estimators.layers import LayerConfig, LiveGuardConfig


def test_replace_path_sets_one_nested_option_and_keeps_the_rest() -> None:
    cfg = FactorGraphConfig(calibration="factory", sensor_suite="tactical")
    new = replace_path(cfg, "live.lag_s", 90.0)
    assert new.live.lag_s == 90.0 and cfg.live.lag_s == 60.0  # a copy; frozen original
    assert new.live.marginalize_every_s == cfg.live.marginalize_every_s
    assert new.graph == cfg.graph and new.calibration == "factory"
    deep = replace_path(cfg, "layer.live_guard.enabled", False)
    assert deep.layer.live_guard.enabled is False and cfg.layer.live_guard.enabled is True
    # JSON lists become tuples (the --set form)
    assert replace_path(cfg, "measurements", ["baro", "mag"]).measurements == ("baro", "mag")


def test_apply_overrides_in_order_and_whole_sections() -> None:
    cfg = apply_overrides(FactorGraphConfig(calibration="none"),
                          {"graph.estimate_field_error": False, "batch.velocity_tol_mps": None,
                           "layer": LayerConfig(live_guard=LiveGuardConfig(enabled=False))})
    assert cfg.graph.estimate_field_error is False
    assert cfg.batch.velocity_tol_mps is None
    assert cfg.layer.live_guard.enabled is False


def test_unknown_path_names_the_fields() -> None:
    cfg = FactorGraphConfig(calibration="none")
    with pytest.raises(KeyError, match="lag_s"):
        replace_path(cfg, "lag_s", 30.0)  # a live option: live.lag_s
    with pytest.raises(KeyError, match="no field 'lagg_s'"):
        replace_path(cfg, "live.lagg_s", 30.0)


def test_sections_validate_their_fields() -> None:
    with pytest.raises(ValueError, match="adaptive_bounds"):
        NoiseConfig(adaptive_bounds=(2.0, 5.0))
    with pytest.raises(ValueError, match="robust_kernel"):
        NoiseConfig(robust_kernel="tukey")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="keyframe_rate_hz"):
        GraphConfig(keyframe_rate_hz=2.0)
    with pytest.raises(ValueError, match="keyframe_s"):
        PrelaunchConfig(keyframe_s=0.5)
    with pytest.raises(ValueError, match="relinearize_skip"):
        LiveConfig(relinearize_skip=0)
    with pytest.raises(ValueError, match="max_iterations"):
        BatchConfig(max_iterations=0)
    # a value set through a path is validated by its section
    with pytest.raises(ValueError, match="lag_s"):
        replace_path(FactorGraphConfig(calibration="none"), "live.lag_s", -1.0)


def test_cross_section_check_and_section_types() -> None:
    # the live window must hold the pre-launch guard, in both modes: the batch starts from a
    # pass of the live smoother (a 30 s window made that pass's rebuild fail at launch
    # on the tactical hour)
    for mode in ("fixed_lag", "batch"):
        with pytest.raises(ValueError, match="prelaunch.guard_s"):
            FactorGraphConfig(calibration="none", mode=mode, live=LiveConfig(lag_s=35.0))
    FactorGraphConfig(calibration="none", live=LiveConfig(lag_s=35.0),
                      prelaunch=PrelaunchConfig(guard_s=10.0))
    with pytest.raises(TypeError, match="live must be a LiveConfig"):
        FactorGraphConfig(calibration="none", live=BatchConfig())  # type: ignore[arg-type]
