"""Configuration of ``inswind serve``: a TOML file, environment overrides, a Zenoh JSON5 file.

Precedence (highest first): ``INSWIND_<SECTION>_<FIELD>`` environment variables, the
TOML file, the defaults below. The Zenoh session configuration is its own JSON5 file
(Zenoh's format, unchanged): the path in ``ZENOH_CONFIG`` if set, else
``[zenoh] config_file``, else Zenoh's default (peer mode, multicast scouting).

Example (all keys optional)::

    [service]
    instance = "inswind-a"
    recordings_dir = "/var/lib/inswind/recordings"
    estimators = ["raw_ins", "fgo"]
    silence_timeout_s = 120
    [metrics]
    port = 9464
    [log]
    level = "info"
    [zenoh]
    config_file = "/etc/inswind/zenoh-service.json5"

Environment overrides use the field name, e.g. ``INSWIND_SERVICE_SILENCE_TIMEOUT_S=30``,
``INSWIND_METRICS_PORT=0`` (0 picks a free port), ``INSWIND_SERVICE_ESTIMATORS=raw_ins``
(comma-separated lists).
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from inswind import InswindError
from inswind.service.keys import validate_id

ENV_PREFIX = "INSWIND_"
DEFAULT_FACTORY = "inswind.estimators.registry:make_estimators"


class ConfigError(InswindError):
    """A configuration file or override that cannot be used."""


@dataclass(frozen=True)
class ServiceSection:
    """The service proper.

    instance : id of this service instance (key chunk, liveliness token).
    recordings_dir : root of the write-ahead recordings (one directory per flight).
    estimators : estimator names handed to the factory (``raw_ins``, ``fgo``).
    estimator_factory : ``module:callable`` with signature ``(names, first_frame) ->
        list[StreamingWindEstimator]``.
    silence_timeout_s : a flight with no accepted frame for this long is finished.
    workers : session worker threads (flights are sharded over them by key).
    finish_workers : threads running ``finish()`` / smoothing off the receive path.
    queue_capacity : bound of each worker's queue (samples); the receive channel has the
        same bound, so a full queue pushes back into Zenoh instead of dropping.
    status_every : publish a Status every this many accepted frames (1 = every frame,
        the acknowledgement granularity of the receiver protocol).
    diag_interval_s : period of ``inswind/v1/service/{instance}/diag`` puts.
    heap_trim_interval_s : return freed heap memory to the OS this often (glibc
        ``malloc_trim``; 0 never): keeps resident memory flat (``service/heap.py``).
    fsync : fsync the write-ahead recording after every frame (else flush only: safe
        against a process crash, not against a power cut).
    max_time_jump_s, max_seq_jump : a frame jumping further ahead than this within a
        flight is rejected as ``implausible`` (protects a flight from one forged frame).
    finished_cache : finished flights kept in memory for queries (older ones are read
        back from disk for exact-key queries).
    scale_out : share flights with other live instances (``ownership.py``); all
        instances must use the same ``recordings_dir``.
    shadow_frames : scale-out: samples kept per flight owned by another instance, to take
        it over without a gap if that instance dies.
    takeover_grace_s : scale-out: wait this long after a membership change before
        rebuilding gained flights from the recordings (the old owner stops writing).
    """

    instance: str = "inswind-1"
    recordings_dir: Path = Path("recordings")
    estimators: tuple[str, ...] = ("raw_ins", "fgo")
    estimator_factory: str = DEFAULT_FACTORY
    silence_timeout_s: float = 120.0
    workers: int = 2
    finish_workers: int = 1
    queue_capacity: int = 4096
    status_every: int = 1
    diag_interval_s: float = 10.0
    heap_trim_interval_s: float = 60.0
    fsync: bool = False
    max_time_jump_s: float = 3600.0
    max_seq_jump: int = 100_000
    finished_cache: int = 1000
    scale_out: bool = False
    shadow_frames: int = 120
    takeover_grace_s: float = 1.0


@dataclass(frozen=True)
class MetricsSection:
    """Prometheus endpoint (always bound to a loopback address)."""

    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = 9464


@dataclass(frozen=True)
class LogSection:
    """Structured JSON logs, one object per line (``file`` empty: standard error)."""

    level: str = "info"
    file: str = ""


@dataclass(frozen=True)
class ZenohSection:
    """Path of the Zenoh JSON5 session config (``ZENOH_CONFIG`` overrides it)."""

    config_file: str = ""


@dataclass(frozen=True)
class Config:
    service: ServiceSection = field(default_factory=ServiceSection)
    metrics: MetricsSection = field(default_factory=MetricsSection)
    log: LogSection = field(default_factory=LogSection)
    zenoh: ZenohSection = field(default_factory=ZenohSection)

    def zenoh_config_path(self, env: Mapping[str, str] | None = None) -> str | None:
        env = os.environ if env is None else env
        path = env.get("ZENOH_CONFIG") or self.zenoh.config_file
        return path or None


_SECTIONS: dict[str, type] = {"service": ServiceSection, "metrics": MetricsSection,
                              "log": LogSection, "zenoh": ZenohSection}


def _coerce(value: Any, typ: Any, where: str) -> Any:
    origin = typing.get_origin(typ)
    try:
        if typ is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("1", "true", "yes", "on"):
                return True
            if isinstance(value, str) and value.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(f"not a boolean: {value!r}")
        if typ is int:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError(f"not an integer: {value!r}")
            return int(value)
        if typ is float:
            if isinstance(value, bool):
                raise ValueError(f"not a number: {value!r}")
            return float(value)
        if typ is str:
            if not isinstance(value, str):
                raise ValueError(f"not a string: {value!r}")
            return value
        if typ is Path:
            return Path(value)
        if origin is tuple:
            items = value.split(",") if isinstance(value, str) else list(value)
            return tuple(str(x).strip() for x in items if str(x).strip())
        if origin in (types.UnionType, typing.Union):  # pragma: no cover - not used yet
            return value
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    raise ConfigError(f"{where}: unsupported type {typ!r}")  # pragma: no cover


def _build(section_cls: type, values: Mapping[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(section_cls)
    names = {f.name for f in dataclasses.fields(section_cls)}
    unknown = set(values) - names
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in values.items()}
    return section_cls(**kwargs)


def load_config(path: str | os.PathLike[str] | None = None,
                env: Mapping[str, str] | None = None) -> Config:
    """Read the TOML file (optional), apply ``INSWIND_*`` overrides, validate."""
    env = os.environ if env is None else env
    raw: dict[str, dict[str, Any]] = {}
    if path is not None:
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"{path}: {exc}") from None
        unknown = set(data) - set(_SECTIONS)
        if unknown:
            raise ConfigError(f"{path}: unknown sections {sorted(unknown)}")
        for name, values in data.items():
            if not isinstance(values, dict):
                raise ConfigError(f"{path}: [{name}] must be a table")
            raw[name] = dict(values)
    for name, section_cls in _SECTIONS.items():
        for sub in dataclasses.fields(section_cls):
            var = f"{ENV_PREFIX}{name}_{sub.name}".upper()
            if var in env:
                raw.setdefault(name, {})[sub.name] = env[var]
    sections = {name: _build(cls, raw.get(name, {}), name) for name, cls in _SECTIONS.items()}
    cfg = Config(**sections)
    validate(cfg)
    return cfg


def validate(cfg: Config) -> None:
    s = cfg.service
    try:
        validate_id(s.instance, "instance")
        for name in s.estimators:
            validate_id(name, "estimator")
    except InswindError as exc:
        raise ConfigError(str(exc)) from None
    if not s.estimators:
        raise ConfigError("service.estimators is empty")
    if ":" not in s.estimator_factory:
        raise ConfigError("service.estimator_factory must be 'module:callable'")
    positive = {"silence_timeout_s": s.silence_timeout_s, "workers": s.workers,
                "finish_workers": s.finish_workers, "queue_capacity": s.queue_capacity,
                "status_every": s.status_every, "diag_interval_s": s.diag_interval_s,
                "max_time_jump_s": s.max_time_jump_s, "max_seq_jump": s.max_seq_jump,
                "finished_cache": s.finished_cache, "shadow_frames": s.shadow_frames,
                "takeover_grace_s": s.takeover_grace_s}
    for key, value in positive.items():
        if not value > 0:
            raise ConfigError(f"service.{key} must be > 0 (got {value})")
    if not s.heap_trim_interval_s >= 0:
        raise ConfigError(f"service.heap_trim_interval_s must be >= 0 "
                          f"(got {s.heap_trim_interval_s})")
    if cfg.metrics.host not in ("127.0.0.1", "::1", "localhost"):
        raise ConfigError("metrics.host must be a loopback address")
    if not 0 <= cfg.metrics.port <= 65535:
        raise ConfigError("metrics.port out of range")
    if cfg.log.level.lower() not in ("debug", "info", "warning", "error"):
        raise ConfigError("log.level must be debug, info, warning or error")
