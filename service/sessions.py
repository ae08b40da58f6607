"""Flight sessions: per-sonde estimators, contract checks, write-ahead, isolation.

No Zenoh in here: a ``SessionTable`` takes raw samples (key, payload bytes, encoding,
receive time) and emits what must be published through an injected ``Outbox``, so the
same code runs live, in tests and under fuzzing. One table belongs to one worker
thread; flights are sharded over tables by key, so a flight's frames are handled in
order by one thread. ``finish()`` runs through an injected ``finisher`` (a thread pool
in the service), off the receive path; the whole-flight batch smoothing of the final
profiles runs through an injected ``final_runner`` (worker processes in the service,
``finals.py``).

The factory builds a flight's estimators from its first frame and may return a
:class:`FlightPlan`: the estimators, the sonde-type entry they were configured from
(shown in the flight's Status) and how the final profiles are recomputed.

Per sample, in order:

1. the key must be ``inswind/v1/telemetry/{station}/{sonde}`` with valid ids
   (``bad_key``), the encoding ``application/json`` with schema ``inswind.Telemetry``
   or none (``encoding``), the payload a valid frame (``decode_frame``: ``oversize``,
   ``undecodable``, ``schema``, ``version``, ``non_finite``, ``implausible``), its ids
   those of the key (``key_mismatch``);
2. against the flight's state: ``seq`` equal to the last accepted one is a
   ``duplicate``, lower is ``out_of_order``; a higher ``seq`` with ``t_ns`` not after
   the last accepted one is ``time_backwards``; a jump beyond ``max_seq_jump`` or
   ``max_time_jump_s`` is ``implausible``. After a flight ended, a frame on its key
   not later than its last frame is judged the same way (a straggler); a later one
   starts a new flight (``flight_id`` = its ``t_ns``). A higher ``seq`` that skips numbers is
   accepted and counted as a gap (``gaps``, ``missing_frames``);
3. the frame is appended to the flight's write-ahead recording, *then* pushed through
   each estimator; completed layers are published; every ``status_every`` frames a
   ``Status`` is published (its ``last_seq`` acknowledges the frame);
4. an ``end_of_flight`` frame (or ``silence_timeout_s`` without an accepted frame)
   ends the session: ``finish()`` runs in the finisher (the layers it closes are
   published); the estimators of the plan's ``final`` get their final profile from a
   batch recomputation of the recording (``final_runner``), the others keep their
   ``finish()`` profile; final profiles are written to the store and published, then
   ``finished.json`` marks the flight done. Live layers of an estimator with a batch
   final carry ``"provisional": true`` in their attachment: the final profile supersedes
   them. If the batch fails, the ``finish()`` profile is published as the final one,
   with ``diagnostics["final_error"]``.

Rejected samples change no state; each is counted per reason (metrics, the flight's
``Status`` if the key names an open flight) and logged (first five per reason, then
every 1000th: a flood of junk on many keys writes a handful of lines, not one per key).
An exception in an estimator is caught and counted; that estimator stops for that flight
(the flight is ``failed`` once all have stopped); the frames are still recorded; other
flights and estimators are untouched.
"""

from __future__ import annotations

import json
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Protocol

import msgspec

from inswind.contract.telemetry import (
    TELEMETRY_SCHEMA,
    FrameRejected,
    TelemetryFrame,
    decode_frame,
)
from inswind.estimators.base import (
    LAYER_SCHEMA,
    PROFILE_SCHEMA,
    FlightProfile,
    LayerWind,
    StreamingWindEstimator,
)
from inswind.service import keys
from inswind.service.config import ProductsSection
from inswind.service.estimation import EstimatorProcessLostError, RemoteEstimator
from inswind.service.finals import FinalJob, FinalResult, FinalRunner, FinalSpec
from inswind.service.keys import BadKeyError, FlightKey
from inswind.service.logs import Logger
from inswind.service.messages import (
    JSON_MIME,
    PRODUCTS_SCHEMA,
    PROFILE_DECODER,
    STATUS_SCHEMA,
    Products,
    Status,
    encode,
)
from inswind.service.metrics import Metrics
from inswind.service.products import ProductsJob
from inswind.service.recording import FlightStore, SegmentRecorder, StoredFlight

ProductsRunner = Callable[[ProductsJob], Future[list[str]]]


@dataclass
class FlightPlan:
    """What an estimator factory returns for one flight.

    estimators : fresh estimator sessions, distinct names.
    sonde_config : the sonde-type entry they were configured from (``default`` for a
        missing or unknown type), shown in the flight's Status.
    final : how the final profiles are recomputed from the recording, or ``None`` (every
        estimator's ``finish()`` profile is final).
    """

    estimators: list[StreamingWindEstimator]
    sonde_config: str | None = None
    final: FinalSpec | None = None


def as_plan(made: Sequence[StreamingWindEstimator] | FlightPlan) -> FlightPlan:
    """A factory's result as a plan (a bare list of estimators is a plan without final)."""
    return made if isinstance(made, FlightPlan) else FlightPlan(list(made))


EstimatorFactory = Callable[[TelemetryFrame], "Sequence[StreamingWindEstimator] | FlightPlan"]
Finisher = Callable[[Callable[[], None]], Any]


class Outbox(Protocol):
    """Where the service's outputs go (Zenoh puts live; a list in tests). Thread-safe."""

    def put(self, key: str, payload: bytes, schema: str, attachment: bytes | None = None) -> None:
        ...


class ListOutbox:
    """Collects outputs in memory (tests, offline replay)."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes, str, bytes | None]] = []
        self._lock = threading.Lock()

    def put(self, key: str, payload: bytes, schema: str, attachment: bytes | None = None) -> None:
        with self._lock:
            self.items.append((key, payload, schema, attachment))

    def of_schema(self, schema: str) -> list[tuple[str, bytes, bytes | None]]:
        with self._lock:
            return [(k, p, a) for k, p, s, a in self.items if s == schema]


def inline_finisher(job: Callable[[], None]) -> None:
    job()


@dataclass(frozen=True)
class SessionLimits:
    """Per-flight limits of a :class:`SessionTable` (from ``[service]``; see
    :class:`inswind.service.config.ServiceSection` for the first six).
    ``estimator_recoveries``: how many times an open flight whose estimator process died
    is rebuilt from its recording in a new one (:meth:`SessionTable._recover`)."""

    silence_timeout_s: float = 120.0
    max_time_jump_s: float = 3600.0
    max_seq_jump: int = 100_000
    status_every: int = 1
    finished_cache: int = 1000
    final_timeout_s: float = 240.0
    estimator_recoveries: int = 1


def check_encoding(encoding: str | None) -> None:
    """Accept ``application/json`` with schema ``inswind.Telemetry`` (or no schema)."""
    if encoding is None:
        raise FrameRejected("encoding", "no encoding declared")
    mime, _, schema = encoding.partition(";")
    if mime != JSON_MIME or schema not in ("", TELEMETRY_SCHEMA):
        raise FrameRejected("encoding", f"{encoding!r} is not {JSON_MIME};{TELEMETRY_SCHEMA}")


def check_order(frame: TelemetryFrame, last_seq: int, last_t_ns: int, limits: SessionLimits) -> int:
    """Sequence/time checks against the last accepted frame; returns the gap (missing count)."""
    if frame.seq == last_seq:
        raise FrameRejected("duplicate", f"seq {frame.seq} already accepted")
    if frame.seq < last_seq:
        raise FrameRejected("out_of_order", f"seq {frame.seq} < last accepted {last_seq}")
    if frame.t_ns <= last_t_ns:
        raise FrameRejected("time_backwards", f"t_ns {frame.t_ns} <= last accepted {last_t_ns}")
    if frame.seq - last_seq > limits.max_seq_jump:
        raise FrameRejected("implausible", f"seq jumps by {frame.seq - last_seq}")
    if (frame.t_ns - last_t_ns) > limits.max_time_jump_s * 1e9:
        raise FrameRejected("implausible", f"time jumps by {(frame.t_ns - last_t_ns) / 1e9:.0f} s")
    return frame.seq - last_seq - 1


def _attachment(flight_id: str, replay: bool, provisional: bool = False) -> bytes:
    return json.dumps({"flight_id": flight_id, "replay": replay, "provisional": provisional},
                      separators=(",", ":")).encode()


@dataclass
class _Finishing:
    """The two parts of an ended flight with a batch final: the live estimators'
    ``finish()`` and the batch. Whichever completes last marks the flight finished."""

    batch: list[str]
    live: dict[str, FlightProfile] | None = None
    info: dict[str, Any] | None = None
    error: str | None = None
    published: bool = False
    stopping: bool = False
    completed: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)


@dataclass
class FlightSession:
    """State of one open flight. Touched only by its table's thread until it ends."""

    key: FlightKey
    flight_id: str
    estimators: list[StreamingWindEstimator]
    recorder: SegmentRecorder | None
    last_rx_ns: int
    state: str = "active"
    last_seq: int = -1
    last_t_ns: int = 0
    frames_accepted: int = 0
    gaps: int = 0
    missing_frames: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    layers: dict[str, int] = field(default_factory=dict)
    emitted: dict[str, set[tuple[str, int]]] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    error: str | None = None
    finish_reason: str | None = None
    sonde_type: str | None = None
    sonde_config: str | None = None
    final: FinalSpec | None = None
    ended_ns: int = 0
    lost: set[str] = field(default_factory=set)
    recoveries: int = 0

    @property
    def provisional(self) -> frozenset[str]:
        """Estimators whose live layers a batch final will supersede."""
        return frozenset(self.final.estimators) if self.final is not None else frozenset()

    @property
    def live_estimators(self) -> list[StreamingWindEstimator]:
        return [e for e in self.estimators if e.name not in self.failed]

    def status(self, instance: str) -> Status:
        return Status(
            station_id=self.key.station, sonde_id=self.key.sonde, flight_id=self.flight_id,
            instance=instance, state=self.state, last_seq=self.last_seq,  # type: ignore[arg-type]
            last_t_ns=self.last_t_ns, frames_accepted=self.frames_accepted,
            rejected=dict(self.rejected), gaps=self.gaps, missing_frames=self.missing_frames,
            layers=dict(self.layers), finish_reason=self.finish_reason,
            error=self.error if not self.failed else
            "; ".join(f"{k}: {v}" for k, v in sorted(self.failed.items())),
            sonde_type=self.sonde_type, sonde_config=self.sonde_config)


class SessionTable:
    """The flights of one worker: route samples, keep sessions, publish outputs.

    Parameters
    ----------
    store : recordings store (write-ahead segments, finish markers, profiles).
    factory : ``first_frame -> [estimators]`` (fresh instances per flight).
    outbox : where outputs are put (thread-safe).
    metrics, logger : injected observability.
    limits : session limits (silence timeout, jump limits, status period).
    instance : this service instance's id (in Status).
    finisher : runs a finish job (default: inline).
    final_runner : computes a batch final (``FinalJob -> Future[FinalResult]``); ``None``
        ignores the plans' ``final`` (every ``finish()`` profile is final).
    products_runner : writes a finished flight's products (``ProductsJob ->
        Future[list[str]]``, ``service/products.py``); ``None``: no products.
    products : which formats, and the station's WIGOS identifier.
    clock_ns : monotonic clock for silence (injected in tests).
    """

    def __init__(self, store: FlightStore, factory: EstimatorFactory, outbox: Outbox,
                 metrics: Metrics, logger: Logger, limits: SessionLimits, instance: str,
                 finisher: Finisher = inline_finisher,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 final_runner: FinalRunner | None = None,
                 products_runner: ProductsRunner | None = None,
                 products: ProductsSection | None = None) -> None:
        self.store = store
        self.factory = factory
        self.outbox = outbox
        self.metrics = metrics
        self.log = logger
        self.limits = limits
        self.instance = instance
        self.finisher = finisher
        self.final_runner = final_runner
        self.products_runner = products_runner
        self.products = products if products is not None else ProductsSection()
        self.clock_ns = clock_ns
        self.sessions: dict[FlightKey, FlightSession] = {}
        self.tombstones: dict[FlightKey, tuple[int, int]] = {}
        self._finished: OrderedDict[tuple[str, FlightKey], bytes] = OrderedDict()
        self._lock = threading.Lock()
        # batch finals submitted and not yet done: (deadline_ns, future), and those whose
        # deadline passed before they started (cancelled: the live profile stands in)
        self._pending_finals: dict[tuple[FlightKey, str], tuple[int, Future[FinalResult]]] = {}
        self._expired_finals: set[tuple[FlightKey, str]] = set()
        self._reject_log: dict[str, int] = {}

    # ----------------------------------------------------------------- samples
    def handle(self, key_expr: str, payload: bytes, encoding: str | None,
               rx_ns: int | None = None) -> str | None:
        """Process one telemetry sample. Returns the rejection reason, or ``None``."""
        rx_ns = self.clock_ns() if rx_ns is None else rx_ns
        self.metrics.frames_in.inc()
        key: FlightKey | None = None
        try:
            try:
                key = keys.parse_telemetry_key(key_expr)
            except BadKeyError as exc:
                raise FrameRejected("bad_key", str(exc)) from None
            check_encoding(encoding)
            frame = decode_frame(payload)
            if frame.station_id != key.station or frame.sonde_id != key.sonde:
                raise FrameRejected("key_mismatch",
                                    f"payload {frame.flight_key} on key {key}")
            session = self.sessions.get(key)
            if session is None:
                last = self.tombstones.get(key)
                if last is not None and frame.t_ns <= last[1]:  # straggler of a finished flight
                    check_order(frame, last[0], last[1], self.limits)
                session = self._start(key, frame, rx_ns)
            else:
                gap = check_order(frame, session.last_seq, session.last_t_ns, self.limits)
                if gap:
                    session.gaps += 1
                    session.missing_frames += gap
                    self.metrics.gaps.inc()
                    self.metrics.missing.inc(gap)
        except FrameRejected as rej:
            self._reject(key, key_expr, rej)
            self.metrics.latency.observe(max(0, self.clock_ns() - rx_ns) / 1e9)
            return rej.reason
        self._accept(session, frame, payload, rx_ns)
        return None

    def _reject(self, key: FlightKey | None, key_expr: str, rej: FrameRejected) -> None:
        self.metrics.rejected.labels(rej.reason).inc()
        session = self.sessions.get(key) if key is not None else None
        if session is not None:
            session.rejected[rej.reason] = session.rejected.get(rej.reason, 0) + 1
        n = self._reject_log.get(rej.reason, 0) + 1  # throttled per reason, never per key
        self._reject_log[rej.reason] = n
        if n <= 5 or n % 1000 == 0:
            self.log.log("warning", "frame_rejected", flight=str(key) if key is not None
                         else "?", key=key_expr[:200],
                         reason=rej.reason, detail=rej.detail[:300], count=n)

    def _start(self, key: FlightKey, frame: TelemetryFrame, rx_ns: int) -> FlightSession:
        flight_id = str(frame.t_ns)
        session = FlightSession(key, flight_id, [], None, rx_ns)
        session.recorder = self.store.open_segment(key, flight_id)
        self._make_estimators(session, frame)
        self.sessions[key] = session
        self.metrics.sessions_started.inc()
        self.metrics.sessions_active.inc()
        self.log.log("info", "session_started", flight=str(key), flight_id=flight_id,
                     estimators=[e.name for e in session.estimators], state=session.state,
                     sonde_type=session.sonde_type, sonde_config=session.sonde_config)
        return session

    def _make_estimators(self, session: FlightSession, frame: TelemetryFrame) -> None:
        session.sonde_type = frame.sonde_type
        try:
            plan = as_plan(self.factory(frame))
            session.estimators = list(plan.estimators)
            session.sonde_config = plan.sonde_config
            if plan.final is not None and self.final_runner is not None:
                names = {e.name for e in session.estimators}
                final = tuple(n for n in plan.final.estimators if n in names)
                session.final = (FinalSpec(final, plan.final.factory, plan.final.options)
                                 if final else None)
            if not session.estimators:
                raise RuntimeError("estimator factory returned no estimator")
        except Exception as exc:  # noqa: BLE001 - isolation: a bad factory fails one flight
            session.estimators = []
            session.state = "failed"
            session.error = f"estimator factory: {exc!r}"
            self.metrics.sessions_failed.inc()
            self.log.log("error", "session_failed", flight=str(session.key), error=session.error)
        for est in session.estimators:
            session.layers.setdefault(est.name, 0)
            session.emitted.setdefault(est.name, set())

    def _push(self, session: FlightSession, frame: TelemetryFrame) -> list[LayerWind]:
        out: list[LayerWind] = []
        for est in session.live_estimators:
            try:
                layers = est.push(frame)
            except Exception as exc:  # noqa: BLE001 - isolation
                self._estimator_failed(session, est.name, exc, "push")
                continue
            emitted = session.emitted.setdefault(est.name, set())
            for layer in layers:
                if (layer.kind, layer.index) in emitted:  # published before a recovery
                    continue
                session.layers[est.name] = session.layers.get(est.name, 0) + 1
                emitted.add((layer.kind, layer.index))
                out.append(layer)
        return out

    def _estimator_failed(self, session: FlightSession, name: str, exc: BaseException,
                          where: str) -> None:
        session.failed[name] = f"{where}: {exc!r}"[:500]
        if isinstance(exc, EstimatorProcessLostError):
            session.lost.add(name)
        self.metrics.estimator_errors.labels(name).inc()
        self.log.log("error", "estimator_failed", flight=str(session.key), estimator=name,
                     where=where, error=repr(exc)[:500],
                     traceback=traceback.format_exc(limit=5)[-2000:])
        recoverable = bool(session.lost) and (
            session.recoveries < self.limits.estimator_recoveries)
        if not session.live_estimators and session.state != "failed" and not recoverable:
            session.state = "failed"
            self.metrics.sessions_failed.inc()

    def _publish_layers(self, session: FlightSession, layers: Iterable[LayerWind],
                        replay: bool = False) -> None:
        att = _attachment(session.flight_id, replay)
        provisional = session.provisional
        att_p = _attachment(session.flight_id, replay, True) if provisional else att
        for layer in layers:
            self.outbox.put(keys.winds_key(layer.estimator, session.key.station,
                                           session.key.sonde),
                            encode(layer), LAYER_SCHEMA,
                            att_p if layer.estimator in provisional else att)
            self.metrics.layers.labels(layer.estimator, layer.kind).inc()

    def _publish_status(self, session: FlightSession) -> None:
        self.outbox.put(keys.status_key(session.key.station, session.key.sonde),
                        encode(session.status(self.instance)), STATUS_SCHEMA, None)

    def _accept(self, session: FlightSession, frame: TelemetryFrame, payload: bytes,
                rx_ns: int) -> None:
        assert session.recorder is not None
        if session.lost:
            self._recover(session)
        assert session.recorder is not None
        session.recorder.append(frame.t_ns, bytes(payload))  # write-ahead, before processing
        session.last_seq = frame.seq
        session.last_t_ns = frame.t_ns
        session.last_rx_ns = rx_ns
        session.frames_accepted += 1
        if session.state == "resumed":
            session.state = "active"
        self.metrics.frames_accepted.inc()
        layers = self._push(session, frame) if session.state != "failed" else []
        self._publish_layers(session, layers)
        if frame.end_of_flight:
            self._end(session, "end_of_flight")  # state "finishing"; publishes the ack
        elif session.frames_accepted % self.limits.status_every == 0 or layers:
            self._publish_status(session)
        self.metrics.latency.observe(max(0, self.clock_ns() - rx_ns) / 1e9)

    # ----------------------------------------------------------------- recovery
    def _recover(self, session: FlightSession, reopen: bool = True) -> None:
        """Rebuild a flight whose estimator process died (``session.lost``).

        The flight's estimators are made again by the factory (which opens them in a new
        process) and every frame of the recording is replayed through them, as a resume
        does; the frames are queued to the process, not waited for, so the other flights'
        acknowledgements are not held up. Estimators are deterministic, so the replay
        re-creates the layers already published with the same values: :meth:`_push`
        publishes only the ``(kind, index)`` not published before. An estimator that had
        failed on its own (an exception, not the process) stays failed. A flight is
        recovered at most ``limits.estimator_recoveries`` times (a frame that kills the
        process would otherwise kill it again on every replay); after that its lost
        estimators stay failed, and its recording and final batch are unaffected."""
        lost, session.lost = session.lost, set()
        if session.recoveries >= self.limits.estimator_recoveries:
            self.log.log("error", "estimators_not_recovered", flight=str(session.key),
                         estimators=sorted(lost), recoveries=session.recoveries)
            self._fail_if_none_left(session)
            return
        session.recoveries += 1
        assert session.recorder is not None
        session.recorder.close()
        session.recorder = None
        try:
            stored = self.store.read_flight_frames(session.key, session.flight_id)
            plan = as_plan(self.factory(stored.frames[0]))
        except Exception as exc:  # noqa: BLE001 - isolation: the flight stays failed
            self.log.log("error", "estimators_not_recovered", flight=str(session.key),
                         estimators=sorted(lost), error=repr(exc)[:500])
            if reopen:
                session.recorder = self.store.open_segment(session.key, session.flight_id)
            self._fail_if_none_left(session)
            return
        session.estimators = list(plan.estimators)
        for name in lost:
            session.failed.pop(name, None)
        if session.live_estimators and session.state == "failed":
            session.state = "active"
        replayed: list[LayerWind] = []
        for frame in stored.frames:
            replayed.extend(self._push(session, frame))
        if reopen:
            session.recorder = self.store.open_segment(session.key, session.flight_id)
        self.metrics.estimator_recoveries.inc()
        self.log.log("warning", "estimators_recovered", flight=str(session.key),
                     estimators=sorted(lost), frames=len(stored.frames),
                     recovery=session.recoveries)
        self._publish_layers(session, replayed)

    def _fail_if_none_left(self, session: FlightSession) -> None:
        if not session.live_estimators and session.state != "failed":
            session.state = "failed"
            self.metrics.sessions_failed.inc()

    # ----------------------------------------------------------------- resume
    def resume(self, stored: StoredFlight) -> None:
        """Rebuild a flight from its recording: replay every frame through fresh estimators.

        Layers produced by the replay are published again (attachment ``replay: true``);
        they carry the same ``(estimator, kind, index)`` and values as the first time, so
        consumers deduplicate on that (see ``docs/service.md``).
        """
        key = stored.key
        if not stored.frames:
            return
        session = FlightSession(key, stored.flight_id, [], None, self.clock_ns(), state="resumed")
        self._make_estimators(session, stored.frames[0])
        replayed: list[LayerWind] = []
        ended = False
        for frame in stored.frames:
            if session.last_seq >= 0:
                gap = frame.seq - session.last_seq - 1
                if gap:
                    session.gaps += 1
                    session.missing_frames += gap
            session.last_seq, session.last_t_ns = frame.seq, frame.t_ns
            session.frames_accepted += 1
            if session.state != "failed":
                replayed.extend(self._push(session, frame))
            if frame.end_of_flight:
                ended = True
                break
        for est in session.live_estimators:  # hosted: the replay's layers, as replays
            if isinstance(est, RemoteEstimator):
                try:
                    layers = est.drain()
                except Exception as exc:  # noqa: BLE001 - isolation
                    self._estimator_failed(session, est.name, exc, "push")
                    continue
                for layer in layers:
                    session.layers[est.name] = session.layers.get(est.name, 0) + 1
                    session.emitted.setdefault(est.name, set()).add((layer.kind, layer.index))
                replayed.extend(layers)
        self.sessions[key] = session
        self.metrics.sessions_active.inc()
        self.metrics.resumed.inc()
        self.log.log("info", "session_resumed", flight=str(key), flight_id=stored.flight_id,
                     frames=len(stored.frames), last_seq=session.last_seq,
                     layers=len(replayed), damaged=stored.damaged, ended=ended)
        self._publish_layers(session, replayed, replay=True)
        if ended:
            self._end(session, "end_of_flight")
            return
        session.recorder = self.store.open_segment(key, stored.flight_id)
        self._publish_status(session)

    # ----------------------------------------------------------------- ending
    def tick(self, now_ns: int | None = None) -> None:
        """End flights silent for longer than ``silence_timeout_s``; give up a batch final
        not started ``final_timeout_s`` after its flight ended (the live profile is then
        published as the final one, so every flight gets a final within that time plus
        one batch)."""
        now_ns = self.clock_ns() if now_ns is None else now_ns
        limit = self.limits.silence_timeout_s * 1e9
        for session in [s for s in self.sessions.values() if now_ns - s.last_rx_ns > limit]:
            self._end(session, "silence")
        with self._lock:
            late = [(k, fut) for k, (deadline, fut) in self._pending_finals.items()
                    if now_ns > deadline]
        for k, fut in late:
            with self._lock:
                self._expired_finals.add(k)
            if not fut.cancel():  # already running: it completes normally
                with self._lock:
                    self._expired_finals.discard(k)
                    self._pending_finals.pop(k, None)

    def _end(self, session: FlightSession, reason: str) -> None:
        del self.sessions[session.key]
        session.ended_ns = self.clock_ns()
        self.tombstones[session.key] = (session.last_seq, session.last_t_ns)
        self.metrics.sessions_active.dec()
        session.finish_reason = reason
        if session.state != "failed":
            session.state = "finishing"
        self._cache_snapshots(session)  # queries see the flight while finish() runs
        self._publish_status(session)
        self.finisher(lambda: self._finish(session, reason))

    def _cache_snapshots(self, session: FlightSession) -> None:
        for est in session.live_estimators:
            try:
                data = encode(est.snapshot())
            except Exception as exc:  # noqa: BLE001
                self.log.log("warning", "snapshot_failed", flight=str(session.key),
                             estimator=est.name, error=repr(exc))
                continue
            self._cache(est.name, session.key, data)

    def _finish(self, session: FlightSession, reason: str) -> None:
        """Finish job (finisher thread): live ``finish()``, the layers it closes, then the
        final profiles, at once or when the batch recomputation of the recording is done.

        The batch is submitted first: it needs only the closed recording, and runs while
        the live estimators (in their process, behind the frames still queued for it)
        finish. A successful batch is published as soon as it is done, whether or not
        the live part is; the flight is marked finished when both are (``_Finishing``)."""
        try:
            if session.lost and session.recorder is not None:
                self._recover(session, reopen=False)
            if session.recorder is not None:
                session.recorder.close()  # the batch reads the complete recording
            live_names = {e.name for e in session.live_estimators}
            batch = sorted(n for n in session.provisional if n in live_names)
            state: _Finishing | None = None
            if batch and self.final_runner is not None and session.final is not None:
                state = _Finishing(batch)
                job = FinalJob(str(self.store.root), self.instance, session.key.station,
                               session.key.sonde, session.flight_id,
                               FinalSpec(tuple(batch), session.final.factory,
                                         session.final.options))
                fut = self.final_runner(job)
                with self._lock:
                    self._pending_finals[(session.key, session.flight_id)] = (
                        session.ended_ns + int(self.limits.final_timeout_s * 1e9), fut)
                st = state
                fut.add_done_callback(lambda f: self._batch_done(session, reason, st, f))
            profiles: dict[str, FlightProfile] = {}
            for est in session.live_estimators:
                try:
                    profiles[est.name] = est.finish()
                    self.metrics.record_timings(est.name, profiles[est.name].diagnostics)
                except Exception as exc:  # noqa: BLE001 - isolation
                    self._estimator_failed(session, est.name, exc, "finish")
            for est in session.live_estimators:  # hosted: the last pushes' layers, in order
                if isinstance(est, RemoteEstimator) and est.name in profiles:
                    try:
                        late = est.collect()
                    except Exception:  # noqa: BLE001 - its profile has the layers
                        late = []
                    for layer in late:
                        session.emitted.setdefault(est.name, set()).add(
                            (layer.kind, layer.index))
                    session.layers[est.name] = session.layers.get(est.name, 0) + len(late)
                    self._publish_layers(session, late)
            for name, prof in profiles.items():
                fresh = [lw for lw in (*prof.layers, *prof.levels)
                         if (lw.kind, lw.index) not in session.emitted.get(name, set())]
                self._publish_layers(session, fresh)
                session.layers[name] = session.layers.get(name, 0) + len(fresh)
            if state is None:
                self._publish_profiles(session, profiles)
                self._done(session, reason, sorted(profiles))
                return
            with state.lock:  # queries see the live profile, not final, until the final
                for name in batch:
                    if name in profiles and not state.published:
                        self._cache(name, session.key, encode(msgspec.structs.replace(
                            profiles[name], finished=False)))
            self._publish_profiles(session, {n: p for n, p in profiles.items()
                                             if n not in batch})
            self._part_done(session, reason, state, live=profiles)
        except Exception as exc:  # noqa: BLE001 - never let a finish job kill the pool
            self._finish_failed(session, exc)

    def _batch_done(self, session: FlightSession, reason: str, state: _Finishing,
                    fut: Future[FinalResult]) -> None:
        """The batch future is done (the pool's thread, or inline): take its result."""
        k = (session.key, session.flight_id)
        with self._lock:
            self._pending_finals.pop(k, None)
            expired = k in self._expired_finals
            self._expired_finals.discard(k)
        if fut.cancelled() and not expired:  # service stopping: the flight stays
            self.log.log("info", "final_cancelled", flight=str(session.key),  # unfinished
                         flight_id=session.flight_id)
            with state.lock:
                state.stopping = True
            return
        try:
            if expired and fut.cancelled():
                raise TimeoutError(f"batch final not started within "
                                   f"{self.limits.final_timeout_s:g} s of the flight's end")
            res = fut.result()
            finals = {n: PROFILE_DECODER.decode(res.profiles[n]) for n in state.batch}
            info = {"final_frames": res.frames, "final_s": round(res.seconds, 3)}
            with state.lock:
                state.published = True
            self._publish_profiles(session, finals)  # out now, live part or not
            self._part_done(session, reason, state, batch_info=info)
        except Exception as exc:  # noqa: BLE001 - the live profile stands in
            self.metrics.estimator_errors.labels("final").inc()
            self.log.log("error", "final_failed", flight=str(session.key),
                         flight_id=session.flight_id, error=repr(exc)[:500])
            self._part_done(session, reason, state, batch_error=repr(exc)[:300])

    def _part_done(self, session: FlightSession, reason: str, state: _Finishing,
                   live: dict[str, FlightProfile] | None = None,
                   batch_info: dict[str, Any] | None = None,
                   batch_error: str | None = None) -> None:
        """One part of a batch-final finish is done; the last one completes the flight."""
        with state.lock:
            if live is not None:
                state.live = live
            if batch_info is not None:
                state.info = batch_info
            if batch_error is not None:
                state.error = batch_error
            batch_part = state.info is not None or state.error is not None
            if state.live is None or not batch_part or state.stopping or state.completed:
                return
            state.completed = True
        try:
            live_p = state.live
            if state.error is not None:  # the live profiles stand in, flagged
                self._publish_profiles(session, {
                    n: msgspec.structs.replace(live_p[n], diagnostics={
                        **live_p[n].diagnostics, "final_error": state.error})
                    for n in state.batch if n in live_p})
            names = sorted(set(live_p) | (set(state.batch) if state.error is None
                                          else set(state.batch) & set(live_p)))
            delay = (self.clock_ns() - session.ended_ns) / 1e9 if session.ended_ns else None
            self._done(session, reason, names, final_delay_s=delay, **(state.info or {}))
        except Exception as exc:  # noqa: BLE001
            self._finish_failed(session, exc)

    def _cache(self, name: str, key: FlightKey, data: bytes) -> None:
        with self._lock:
            self._finished[(name, key)] = data
            self._finished.move_to_end((name, key))
            while len(self._finished) > self.limits.finished_cache:
                self._finished.popitem(last=False)

    def _publish_profiles(self, session: FlightSession,
                          profiles: dict[str, FlightProfile]) -> None:
        """Write final profiles to the store, keep them for queries, put them on the bus."""
        encoded = {name: encode(prof) for name, prof in profiles.items()}
        for name, data in encoded.items():
            self.store.write_profile(session.key, session.flight_id, name, data)
        for name, data in encoded.items():
            self._cache(name, session.key, data)
        for name, data in encoded.items():
            self.outbox.put(keys.profile_key(name, session.key.station, session.key.sonde),
                            data, PROFILE_SCHEMA, _attachment(session.flight_id, False))

    def _done(self, session: FlightSession, reason: str, names: list[str],
              **log_fields: Any) -> None:
        """Mark the flight finished on disk, publish its last Status, count and log it."""
        if session.state != "failed":
            session.state = "finished"
        self.store.mark_finished(session.key, session.flight_id, {
            "last_seq": session.last_seq, "last_t_ns": session.last_t_ns,
            "frames": session.frames_accepted, "state": session.state, "reason": reason,
            "estimators": names, "failed": session.failed})
        self._publish_status(session)
        self.metrics.sessions_finished.labels(reason).inc()
        self.log.log("info", "session_finished", flight=str(session.key),
                     flight_id=session.flight_id, reason=reason, state=session.state,
                     frames=session.frames_accepted, layers=session.layers,
                     rejected=session.rejected, **log_fields)
        self._write_products(session, names)

    def _write_products(self, session: FlightSession, names: list[str]) -> None:
        """Hand a finished flight's final profiles to the products runner, if configured;
        announce the files (or the error) on ``products_key`` when it is done."""
        if (self.products_runner is None or not self.products.formats or not names
                or session.state != "finished"):
            return
        opts = session.final.options if session.final is not None else None
        job = ProductsJob(str(self.store.root), self.instance, session.key.station,
                          session.key.sonde, session.flight_id, tuple(names),
                          self.products.formats, self.products.wigos_id or None,
                          session.sonde_type,
                          str(getattr(opts, "sensor_preset", "paper")),
                          str(getattr(opts, "calibration", "none")))
        try:
            fut = self.products_runner(job)
        except Exception as exc:  # noqa: BLE001 - a stopping pool: the flight stays finished
            self._products_done(session, job, None, exc)
            return
        fut.add_done_callback(lambda f: self._products_done(session, job, f, None))

    def _products_done(self, session: FlightSession, job: ProductsJob,
                       fut: Future[list[str]] | None, error: BaseException | None) -> None:
        files: list[str] = []
        if fut is not None and not fut.cancelled():
            error = fut.exception()
            if error is None:
                files = fut.result()
        elif fut is not None:
            return  # cancelled: the service is stopping
        if error is not None:
            self.metrics.estimator_errors.labels("products").inc()
            self.log.log("error", "products_failed", flight=str(session.key),
                         flight_id=session.flight_id, error=repr(error)[:500])
        else:
            self.log.log("info", "products_written", flight=str(session.key),
                         flight_id=session.flight_id, files=files)
        msg = Products(station_id=session.key.station, sonde_id=session.key.sonde,
                       flight_id=session.flight_id, estimators=list(job.estimators),
                       files=files, error=None if error is None else repr(error)[:300])
        self.outbox.put(keys.products_key(session.key.station, session.key.sonde),
                        encode(msg), PRODUCTS_SCHEMA, _attachment(session.flight_id, False))

    def _finish_failed(self, session: FlightSession, exc: BaseException) -> None:
        session.state = "failed"
        session.error = f"finish: {exc!r}"[:500]
        self.metrics.sessions_failed.inc()
        self.log.log("error", "finish_failed", flight=str(session.key), error=repr(exc),
                     traceback=traceback.format_exc(limit=5)[-2000:])
        try:
            self._publish_status(session)
        except Exception:  # noqa: BLE001
            pass

    @staticmethod
    def _free(session: FlightSession) -> None:
        """Free a dropped flight's hosted estimators (an unfinished flight's state)."""
        for est in session.estimators:
            if isinstance(est, RemoteEstimator):
                est.close()

    def close(self) -> None:
        """Graceful stop: finish every open recording cleanly; flights stay unfinished
        (they resume on the next start)."""
        for session in list(self.sessions.values()):
            self._free(session)
            if session.recorder is not None:
                try:
                    session.recorder.close()
                except Exception as exc:  # noqa: BLE001
                    self.log.log("error", "recorder_close_failed", flight=str(session.key),
                                 error=repr(exc))
            self.log.log("info", "session_suspended", flight=str(session.key),
                         flight_id=session.flight_id, last_seq=session.last_seq)
        self.metrics.sessions_active.dec(len(self.sessions))
        self.sessions.clear()

    def release(self, key: FlightKey) -> None:
        """Drop a flight without finishing it (another instance takes it over)."""
        session = self.sessions.pop(key, None)
        if session is None:
            return
        self._free(session)
        if session.recorder is not None:
            session.recorder.close()
        self.metrics.sessions_active.dec()
        self.log.log("info", "session_released", flight=str(key), flight_id=session.flight_id,
                     last_seq=session.last_seq)

    # ----------------------------------------------------------------- queries
    def profiles(self, match: Callable[[str], bool]) -> list[tuple[str, bytes]]:
        """Profiles whose profile key satisfies ``match``: current (snapshot) for open
        flights, final for finished ones kept in memory. Call on the table's thread."""
        out: list[tuple[str, bytes]] = []
        seen: set[str] = set()
        for key, session in self.sessions.items():
            for est in session.live_estimators:
                k = keys.profile_key(est.name, key.station, key.sonde)
                if not match(k):
                    continue
                try:
                    out.append((k, encode(est.snapshot())))
                    seen.add(k)
                except Exception as exc:  # noqa: BLE001
                    self.log.log("warning", "snapshot_failed", flight=str(key),
                                 estimator=est.name, error=repr(exc))
        with self._lock:
            finished = list(self._finished.items())
        for (name, key), data in finished:
            k = keys.profile_key(name, key.station, key.sonde)
            if k not in seen and match(k):
                out.append((k, data))
                seen.add(k)
        return out

    def load_tombstones(self, infos: dict[FlightKey, tuple[int, int]]) -> None:
        for key, last in infos.items():
            if key not in self.sessions:
                self.tombstones[key] = last
