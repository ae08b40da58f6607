"""Prometheus metrics of one service instance (own registry: no global state).

Exposed names (``/metrics`` on ``127.0.0.1:<port>``):

* ``inswind_frames_in_total`` — telemetry samples taken off the bus.
* ``inswind_frames_accepted_total`` — frames recorded and processed.
* ``inswind_frames_rejected_total{reason}`` — rejections per reason (``REJECT_REASONS``
  of the telemetry contract plus the service's ``encoding``, ``bad_key``,
  ``key_mismatch``).
* ``inswind_frame_gaps_total`` / ``inswind_frames_missing_total`` — sequence gaps.
* ``inswind_sessions_active`` (gauge), ``inswind_sessions_started_total``,
  ``inswind_sessions_finished_total{reason}``, ``inswind_sessions_failed_total``.
* ``inswind_estimator_errors_total{estimator}``.
* ``inswind_layers_published_total{estimator,kind}``.
* ``inswind_processing_latency_seconds`` (histogram) — from taking a sample off the
  bus to the end of publishing what it produced.
* ``inswind_queue_depth`` (gauge) — samples waiting in the worker queues.
* ``inswind_resumed_flights_total`` — flights rebuilt from recordings at start.
* ``inswind_estimator_recoveries_total`` — open flights rebuilt in a new estimator
  process from their recordings after their estimator process died.
* ``inswind_recordings_quarantined_total`` — unfinished recordings that failed their
  checks at resume (CRC, undecodable, implausible frames) and were moved aside.
* ``inswind_thread_failures_total{thread}`` — service threads ended by an unexpected
  error (the service is then not live; ``serve`` exits non-zero).
* ``inswind_ready`` (gauge, 0/1) — the readiness of ``/readyz`` at the last check.
* ``inswind_build_info{version,python,zenoh}`` (gauge, always 1) — what is running.
* ``process_*`` — prometheus_client's process collector: resident and virtual memory,
  CPU seconds, open and maximum file descriptors, start time (Linux ``/proc``).

``/healthz`` and ``/readyz`` share the port (``service/health.py``).
"""

from __future__ import annotations

import platform
import threading
from collections.abc import Mapping

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, ProcessCollector
from prometheus_client.exposition import generate_latest

from inswind import __version__
from inswind.contract.telemetry import REJECT_REASONS

SERVICE_REJECT_REASONS = (*REJECT_REASONS, "encoding", "bad_key", "key_mismatch")

LATENCY_BUCKETS_S = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0,
                     2.0, 5.0)


class Metrics:
    """All counters of one instance in a private ``CollectorRegistry``."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        self.frames_in = Counter("inswind_frames_in", "Telemetry samples taken off the bus",
                                 registry=r)
        self.frames_accepted = Counter("inswind_frames_accepted", "Frames recorded and processed",
                                       registry=r)
        self.rejected = Counter("inswind_frames_rejected", "Rejected frames", ["reason"],
                                registry=r)
        for reason in SERVICE_REJECT_REASONS:
            self.rejected.labels(reason)
        self.gaps = Counter("inswind_frame_gaps", "Sequence gaps (accepted)", registry=r)
        self.missing = Counter("inswind_frames_missing", "Frames skipped by gaps", registry=r)
        self.sessions_active = Gauge("inswind_sessions_active", "Open flight sessions",
                                     registry=r)
        self.sessions_started = Counter("inswind_sessions_started", "Sessions started",
                                        registry=r)
        self.sessions_finished = Counter("inswind_sessions_finished", "Sessions finished",
                                         ["reason"], registry=r)
        self.sessions_failed = Counter("inswind_sessions_failed", "Sessions failed", registry=r)
        self.estimator_errors = Counter("inswind_estimator_errors", "Estimator exceptions",
                                        ["estimator"], registry=r)
        self.layers = Counter("inswind_layers_published", "Layer winds published",
                              ["estimator", "kind"], registry=r)
        self.latency = Histogram("inswind_processing_latency_seconds",
                                 "Sample taken off the bus -> its outputs published",
                                 buckets=LATENCY_BUCKETS_S, registry=r)
        self.queue_depth = Gauge("inswind_queue_depth", "Samples waiting in worker queues",
                                 registry=r)
        self.estimator_recoveries = Counter(
            "inswind_estimator_recoveries", "Flights rebuilt in a new estimator process from "
            "their recordings after their estimator process died", registry=r)
        self.resumed = Counter("inswind_resumed_flights", "Flights resumed from recordings",
                               registry=r)
        self.quarantined = Counter("inswind_recordings_quarantined",
                                   "Unfinished recordings moved aside at resume", registry=r)
        self.thread_failures = Counter("inswind_thread_failures",
                                       "Service threads ended by an unexpected error",
                                       ["thread"], registry=r)
        self.ready = Gauge("inswind_ready", "Readiness at the last health check (0/1)",
                           registry=r)
        self.build_info = Gauge("inswind_build_info", "Versions of what is running (always 1)",
                                ["version", "python", "zenoh"], registry=r)
        self.build_info.labels(__version__, platform.python_version(), _zenoh_version()).set(1)
        ProcessCollector(registry=r)
        self._timings: dict[str, dict[str, float]] = {}
        self._timings_lock = threading.Lock()

    def record_timings(self, estimator: str, diagnostics: Mapping[str, object]) -> None:
        """Keep the wall-clock entries of a finished profile's diagnostics (the last
        flight's per estimator) for ``ServiceDiag.estimator_timings``."""
        from inswind.service.messages import WALL_CLOCK_DIAGNOSTICS

        found = {k: float(v) for k, v in diagnostics.items()
                 if k in WALL_CLOCK_DIAGNOSTICS and isinstance(v, (int, float))}
        if found:
            with self._timings_lock:
                self._timings[estimator] = found

    def timings(self) -> dict[str, dict[str, float]]:
        with self._timings_lock:
            return {k: dict(v) for k, v in self._timings.items()}

    def value(self, name: str, labels: dict[str, str] | None = None) -> float:
        """Current value of a sample (``0.0`` if absent); for tests and diagnostics."""
        v = self.registry.get_sample_value(name, labels or {})
        return 0.0 if v is None else float(v)

    def rejected_by_reason(self) -> dict[str, int]:
        return {reason: int(self.value("inswind_frames_rejected_total", {"reason": reason}))
                for reason in SERVICE_REJECT_REASONS}

    def exposition(self) -> bytes:
        return generate_latest(self.registry)



def _zenoh_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eclipse-zenoh")
    except PackageNotFoundError:  # pragma: no cover - zenoh is a service dependency
        return "unknown"
