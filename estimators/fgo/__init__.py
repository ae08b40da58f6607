"""The factor-graph wind estimator ``fgo`` as a package of parts that hand each other data.

=====================  ================================================================
``config``             :class:`FactorGraphConfig`
``noise``              :class:`SensorNoise`: datasheet and calibration to graph noise
``keys``, ``records``  variable keys; keyframes, measurement records, graph increments
``measurements``       the measurement registry and its factories, adaptive noise
``builder``            :class:`GraphBuilder`: frames to graph increments
``factors``,           the custom factors; the vectorised magnetometer block
``mag_block``
``engine``             the engine protocol (:class:`Engine`) and what engines return
``live``, ``batch``    the fixed-lag engine and the whole-flight batch engine
``guard``              :class:`LiveGuard`, the live smoother's consistency test
``estimator``          :class:`FactorGraphEstimator`, the facade that owns the layers
``solver``             Levenberg-Marquardt, elimination ordering, marginals
=====================  ================================================================

The geodesy and the model-field cache the graph uses are in :mod:`inswind.models`
(:mod:`~inswind.models.geodesy`, :mod:`~inswind.models.field_cache`). The structure is
described in docs/decisions/0014-fgo-package-and-config.md.
"""

from inswind.estimators.fgo.builder import GraphBuilder
from inswind.estimators.fgo.config import (
    BatchConfig,
    FactorGraphConfig,
    GraphConfig,
    LiveConfig,
    NoiseConfig,
    PrelaunchConfig,
    apply_overrides,
    replace_path,
)
from inswind.estimators.fgo.engine import Engine, EngineUpdate, KeyframeState
from inswind.estimators.fgo.estimator import ESTIMATOR_NAME, FactorGraphEstimator, WindSample
from inswind.estimators.fgo.guard import LiveGuard
from inswind.estimators.fgo.keys import (
    FIELD_ERROR_KEY,
    HARD_IRON_KEY,
    IMU_AXIS_KEY,
    IMU_TEMPCO_KEY,
    MAG_AXIS_ERROR_KEY,
    B,
    V,
    X,
)
from inswind.estimators.fgo.measurements import (
    MEASUREMENT_FACTORIES,
    AdaptiveNoise,
    MeasurementContext,
    register_measurement,
)
from inswind.estimators.fgo.noise import (
    BIAS_FLICKER_HORIZON_S,
    BIAS_MODELS,
    BiasModel,
    SensorNoise,
    axis_error_mask,
    in_run_bias_gm,
)
from inswind.estimators.fgo.records import GraphIncrement, Keyframe, MeasurementRecord
from inswind.estimators.fgo.solver import (
    ConsistentMarginals,
    QrMarginals,
    solve_levenberg_marquardt,
)

__all__ = [
    "ESTIMATOR_NAME",
    "FactorGraphEstimator",
    "FactorGraphConfig",
    "NoiseConfig",
    "GraphConfig",
    "PrelaunchConfig",
    "LiveConfig",
    "BatchConfig",
    "replace_path",
    "apply_overrides",
    "SensorNoise",
    "axis_error_mask",
    "in_run_bias_gm",
    "BiasModel",
    "BIAS_MODELS",
    "BIAS_FLICKER_HORIZON_S",
    "WindSample",
    "GraphBuilder",
    "Engine",
    "EngineUpdate",
    "KeyframeState",
    "LiveGuard",
    "Keyframe",
    "MeasurementRecord",
    "MeasurementContext",
    "GraphIncrement",
    "MEASUREMENT_FACTORIES",
    "register_measurement",
    "AdaptiveNoise",
    "X",
    "V",
    "B",
    "HARD_IRON_KEY",
    "FIELD_ERROR_KEY",
    "MAG_AXIS_ERROR_KEY",
    "IMU_AXIS_KEY",
    "IMU_TEMPCO_KEY",
    "QrMarginals",
    "ConsistentMarginals",
    "solve_levenberg_marquardt",
]
