"""A dead estimator process: its flights are rebuilt from their recordings in a new one.

The host process is killed with SIGKILL mid-flight (what a native crash or the
out-of-memory killer does). The flights it held must end with the profile and the live
layers of an uninterrupted run (each layer published once, none lost), a flight in
another process must be untouched, and a flight is rebuilt at most
``SessionLimits.estimator_recoveries`` times.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from service_fakes import FakeEstimator, make_frames  # noqa: E402

from inswind.contract.telemetry import encode_frame  # noqa: E402
from inswind.estimators.base import LAYER_SCHEMA, PROFILE_SCHEMA  # noqa: E402
from inswind.service import keys  # noqa: E402
from inswind.service.estimation import EstimatorHost  # noqa: E402
from inswind.service.keys import FlightKey  # noqa: E402
from inswind.service.logs import ListLogger  # noqa: E402
from inswind.service.messages import (  # noqa: E402
    LAYER_DECODER,
    PROFILE_DECODER,
    STATUS_DECODER,
    STATUS_SCHEMA,
)
from inswind.service.metrics import Metrics  # noqa: E402
from inswind.service.recording import FlightStore  # noqa: E402
from inswind.service.sessions import ListOutbox, SessionLimits, SessionTable  # noqa: E402

ENC = "application/json;inswind.Telemetry"
NAMES = ["raw_ins", "fgo"]


def _kill(host: EstimatorHost) -> None:
    pid = host.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 10.0
    while host.alive and time.monotonic() < deadline:  # the pipe's EOF marks it dead
        time.sleep(0.02)
    assert not host.alive


def _table(root: Path, host: EstimatorHost, limits: SessionLimits):
    out, metrics, log = ListOutbox(), Metrics(), ListLogger()
    factory = lambda f: host.open("service_fakes:make_fake", NAMES, f, None)  # noqa: E731
    table = SessionTable(FlightStore(root, "t"), factory, out, metrics, log, limits, "t")
    return table, out, metrics, log


def _reference(frames, name):
    est = FakeEstimator(name, frames[0])
    for f in frames:
        est.push(f)
    return est.finish()


def _layers(out: ListOutbox, name: str, sonde: str):
    return [LAYER_DECODER.decode(p) for k, p, _ in out.of_schema(LAYER_SCHEMA)
            if k == keys.winds_key(name, "STN1", sonde)]


def _profiles(out: ListOutbox, sonde: str):
    return {p.estimator: p for p in (PROFILE_DECODER.decode(d)
                                     for _, d, _ in out.of_schema(PROFILE_SCHEMA))
            if p.sonde_id == sonde}


def _status(out: ListOutbox, sonde: str):
    return [STATUS_DECODER.decode(p) for k, p, _ in out.of_schema(STATUS_SCHEMA)
            if k.endswith(f"/{sonde}")][-1]


def test_killed_process_flights_rebuilt_and_equal_to_an_uninterrupted_run(
        tmp_path: Path) -> None:
    host, other_host = EstimatorHost(), EstimatorHost()
    try:
        table, out, metrics, log = _table(tmp_path / "a", host, SessionLimits())
        other, out_o, _, _ = _table(tmp_path / "b", other_host, SessionLimits())
        a = make_frames("STN1", "S1", 55, seed=1)
        b = make_frames("STN1", "S2", 55, seed=2)  # same process as S1
        c = make_frames("STN1", "S3", 55, seed=3)  # another process
        k = {s: keys.telemetry_key("STN1", s) for s in ("S1", "S2", "S3")}
        for j in range(55):
            if j == 21:  # the process has run frames 0-20: layers 0 and 1 are waiting
                for session in table.sessions.values():
                    session.estimators[0]._flight.link.call("sync")  # type: ignore[attr-defined]
            if j == 22:  # frame 21's push published them: the replay must not repeat them
                assert all(len(_layers(out, n, s)) == 2 for n in NAMES for s in ("S1", "S2"))
                _kill(host)
            assert table.handle(k["S1"], encode_frame(a[j]), ENC) is None
            assert table.handle(k["S2"], encode_frame(b[j]), ENC) is None
            assert other.handle(k["S3"], encode_frame(c[j]), ENC) is None
        assert host.restarts == 1 and other_host.restarts == 0
        assert metrics.value("inswind_estimator_recoveries_total") == 2  # S1 and S2
        for sonde, frames, o in (("S1", a, out), ("S2", b, out), ("S3", c, out_o)):
            got = _profiles(o, sonde)
            for name in NAMES:
                ref = _reference(frames, name)
                assert got[name] == ref
                assert _layers(o, name, sonde) == list(ref.layers)  # once each, in order
            assert _status(o, sonde).state == "finished"
        events = [r["event"] for r in log.records]
        assert events.count("estimators_recovered") == 2
        table.close()
        other.close()
    finally:
        host.close()
        other_host.close()


def test_a_flight_is_rebuilt_at_most_estimator_recoveries_times(tmp_path: Path) -> None:
    host = EstimatorHost()
    try:
        table, out, metrics, log = _table(tmp_path, host, SessionLimits(estimator_recoveries=1))
        frames = make_frames("STN1", "S1", 45, seed=4)
        key = keys.telemetry_key("STN1", "S1")
        for j, f in enumerate(frames):
            if j in (12, 30):
                _kill(host)
            assert table.handle(key, encode_frame(f), ENC) is None  # every frame recorded
        assert host.restarts == 1  # the second death left the flight failed: no new open
        assert metrics.value("inswind_estimator_recoveries_total") == 1
        st = _status(out, "S1")
        assert st.state == "failed" and st.frames_accepted == 45
        assert "estimator process gone" in (st.error or "")
        assert [r["event"] for r in log.records].count("estimators_not_recovered") == 1
        stored = FlightStore(tmp_path, "t").read_flight_frames(FlightKey("STN1", "S1"),
                                                              str(frames[0].t_ns))
        assert [f.seq for f in stored.frames] == [f.seq for f in frames]  # nothing lost
        table.close()
    finally:
        host.close()
