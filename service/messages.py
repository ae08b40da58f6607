"""Messages the service publishes besides the estimators' own, and their wire encoding.

Every payload is JSON (msgspec, canonical) with the Zenoh encoding
``application/json;<schema name>`` (``zenoh.Encoding.APPLICATION_JSON.with_schema``),
using the same schema names as the MCAP channels:

* ``inswind.Telemetry``     (in)  ``contract.telemetry.TelemetryFrame``
* ``inswind.LayerWind``     (out) ``estimators.base.LayerWind``
* ``inswind.FlightProfile`` (out) ``estimators.base.FlightProfile``
* ``inswind.Status``        (out) ``Status`` below
* ``inswind.ServiceDiag``   (out) ``ServiceDiag`` below

A profile's payload is a function of the flight's frames only: the wall-clock timings
that estimators keep in ``FlightProfile.diagnostics`` (``WALL_CLOCK_DIAGNOSTICS``) are
left out of it by ``encode`` and reported in ``ServiceDiag.estimator_timings`` instead,
so identical flights give identical profile bytes.
"""

from __future__ import annotations

import json
from typing import Literal

import msgspec

from inswind.contract.telemetry import TELEMETRY_SCHEMA
from inswind.estimators.base import LAYER_SCHEMA, PROFILE_SCHEMA, FlightProfile, LayerWind

STATUS_SCHEMA = "inswind.Status"
DIAG_SCHEMA = "inswind.ServiceDiag"
PRODUCTS_SCHEMA = "inswind.Products"
SCHEMAS = (TELEMETRY_SCHEMA, LAYER_SCHEMA, PROFILE_SCHEMA, STATUS_SCHEMA, DIAG_SCHEMA,
           PRODUCTS_SCHEMA)
JSON_MIME = "application/json"

SessionState = Literal["active", "resumed", "finishing", "finished", "failed"]


class Status(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """State of one flight session (``inswind/v1/status/{station}/{sonde}``).

    ``last_seq`` is the highest sequence number durably recorded (write-ahead) and
    handed to the flight's estimators: a receiver may drop every buffered frame up to it
    (a frame recorded but not yet estimated is replayed from the recording by a resume;
    it is the acknowledgement of the at-least-once protocol in ``docs/service.md``).
    ``rejected`` counts this flight's rejected frames per reason; ``gaps`` the number of
    sequence jumps, ``missing_frames`` the frames they skipped (accepted, not rejections).
    ``layers`` counts layers emitted per estimator. ``finish_reason`` is
    ``end_of_flight``, ``silence`` or ``None`` while active. ``sonde_type`` is the first
    frame's (``None`` if it had none); ``sonde_config`` the ``[sonde_types]`` entry the
    flight's estimators were configured from: that type, or ``default``.
    """

    station_id: str
    sonde_id: str
    flight_id: str
    instance: str
    state: SessionState
    last_seq: int
    last_t_ns: int
    frames_accepted: int
    rejected: dict[str, int]
    gaps: int
    missing_frames: int
    layers: dict[str, int]
    finish_reason: str | None = None
    error: str | None = None
    sonde_type: str | None = None
    sonde_config: str | None = None


#: Diagnostics entries of the estimators that measure wall-clock time (they differ run
#: to run for the same frames): kept out of profile payloads, reported in ServiceDiag.
WALL_CLOCK_DIAGNOSTICS = frozenset({
    # fgo, fixed-lag smoother (estimators/fgo/live.py, FixedLagEngine.diagnostics)
    "update_ms_median", "update_ms_p99", "update_ms_max", "update_s_total",
    "covariance_s_total",
    # fgo, whole-flight batch (estimators/fgo/batch.py, BatchEngine.finish;
    # estimators/fgo/estimator.py adds the layers)
    "batch_init_s", "batch_solve_s", "batch_marginals_s", "batch_layers_s", "batch_total_s",
})


def split_timings(profile: FlightProfile) -> tuple[FlightProfile, dict[str, float]]:
    """``(profile without wall-clock entries, those entries)``."""
    diag = profile.diagnostics
    timings = {k: float(v) for k, v in diag.items()  # type: ignore[arg-type]
               if k in WALL_CLOCK_DIAGNOSTICS and isinstance(v, (int, float))}
    if not any(k in WALL_CLOCK_DIAGNOSTICS for k in diag):
        return profile, timings
    kept = {k: v for k, v in diag.items() if k not in WALL_CLOCK_DIAGNOSTICS}
    return msgspec.structs.replace(profile, diagnostics=kept), timings


class ServiceDiag(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Service-wide counters (``inswind/v1/service/{instance}/diag``).

    ``estimator_timings`` holds, per estimator, the wall-clock timings (seconds or
    milliseconds as their names say) of the last flight it finished here
    (``WALL_CLOCK_DIAGNOSTICS``); ``ready`` is the readiness of ``/readyz``.
    """

    instance: str
    uptime_s: float
    frames_in: int
    frames_accepted: int
    rejected: dict[str, int]
    sessions_active: int
    sessions_failed: int
    sessions_finished: int
    queue_depth: int
    resumed_flights: int
    owned_flights: list[str] = []
    live_instances: list[str] = []
    estimator_timings: dict[str, dict[str, float]] = {}
    ready: bool | None = None


class Products(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The meteorological products of a finished flight (``inswind/v1/products/{station}/
    {sonde}``), written into its recording folder (``docs/products.md``).

    ``files`` are paths relative to the service's recordings directory, one CSV, CF-NetCDF
    and WMO BUFR file per estimator with a final profile (and a PNG if configured), in
    the order :func:`inswind.products.write_products` writes them; ``error`` says why
    none were written (then ``files`` is empty).
    """

    station_id: str
    sonde_id: str
    flight_id: str
    estimators: list[str]
    files: list[str]
    error: str | None = None


def _enc_hook(obj: object) -> object:
    """Encode numpy scalars/arrays that estimators may leave in messages (as Python numbers)."""
    item = getattr(obj, "tolist", None)
    if callable(item):
        return item()
    raise NotImplementedError(f"cannot encode {type(obj).__name__}")


_ENCODER = msgspec.json.Encoder(enc_hook=_enc_hook)
STATUS_DECODER = msgspec.json.Decoder(Status)
DIAG_DECODER = msgspec.json.Decoder(ServiceDiag)
LAYER_DECODER = msgspec.json.Decoder(LayerWind)
PROFILE_DECODER = msgspec.json.Decoder(FlightProfile)
PRODUCTS_DECODER = msgspec.json.Decoder(Products)


def encode(msg: msgspec.Struct) -> bytes:
    """Canonical JSON bytes of a message (floats round-trip exactly). A ``FlightProfile``
    is encoded without its wall-clock diagnostics (``split_timings``)."""
    if isinstance(msg, FlightProfile):
        msg = split_timings(msg)[0]
    return _ENCODER.encode(msg)


def encoding_string(schema: str) -> str:
    """The Zenoh encoding string, e.g. ``application/json;inswind.LayerWind``."""
    return f"{JSON_MIME};{schema}"


def zenoh_encoding(schema: str):  # noqa: ANN201 - zenoh.Encoding, imported lazily
    import zenoh

    return zenoh.Encoding.APPLICATION_JSON.with_schema(schema)


def schema_json(struct: type[msgspec.Struct], title: str) -> str:
    """JSON Schema (draft 2020-12) of a message type."""
    schema = msgspec.json.schema(struct)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = title
    return json.dumps(schema, indent=1, sort_keys=True)
