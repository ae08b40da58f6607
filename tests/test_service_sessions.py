"""SessionTable without Zenoh: contract checks, write-ahead, isolation, resume, fuzzing."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent))

from service_fakes import FakeEstimator, make_fake, make_frames  # noqa: E402

from inswind.contract.mcap_io import read_flight  # noqa: E402
from inswind.contract.telemetry import (  # noqa: E402
    MAX_PAYLOAD_BYTES,
    REJECT_REASONS,
    FrameRejected,
    TelemetryFrame,
    decode_frame,
    encode_frame,
)
from inswind.estimators.base import LAYER_SCHEMA, PROFILE_SCHEMA  # noqa: E402
from inswind.service import keys  # noqa: E402
from inswind.service.config import load_config  # noqa: E402
from inswind.service.finals import inline_final_runner  # noqa: E402
from inswind.service.keys import FlightKey  # noqa: E402
from inswind.service.logs import ListLogger  # noqa: E402
from inswind.service.messages import (  # noqa: E402
    LAYER_DECODER,
    PROFILE_DECODER,
    STATUS_DECODER,
    STATUS_SCHEMA,
)
from inswind.service.metrics import SERVICE_REJECT_REASONS, Metrics  # noqa: E402
from inswind.service.recording import FlightStore  # noqa: E402
from inswind.service.service import factory_from_config  # noqa: E402
from inswind.service.sessions import ListOutbox, SessionLimits, SessionTable  # noqa: E402

ENC = "application/json;inswind.Telemetry"
# JSON has no NaN/inf: a literal NaN is undecodable, and msgspec reports an overflowing
# number (1e999) as a schema error ("Number out of range") before validate_frame's
# non_finite check can see it. Accept either name for that case.
NONFINITE = "schema"
K1 = keys.telemetry_key("STN1", "S1")


class Clock:
    def __init__(self) -> None:
        self.t = 1_000_000_000

    def __call__(self) -> int:
        return self.t


def make_table(root: Path, factory=None, limits: SessionLimits | None = None,
               clock: Clock | None = None):
    out, metrics, log = ListOutbox(), Metrics(), ListLogger()
    table = SessionTable(FlightStore(root, "t"), factory or (lambda f: make_fake(["raw_ins"], f)),
                         out, metrics, log, limits or SessionLimits(), "t",
                         clock_ns=clock or Clock())
    return table, out, metrics, log


def profiles_of(out: ListOutbox) -> dict[str, object]:
    return {PROFILE_DECODER.decode(p).estimator: PROFILE_DECODER.decode(p)
            for _, p, _ in out.of_schema(PROFILE_SCHEMA)}


def reference_profile(frames: list[TelemetryFrame], name: str = "raw_ins"):
    est = FakeEstimator(name, frames[0])
    live = [lw for f in frames for lw in est.push(f)]
    return live, est.finish()


def test_good_flight_layers_status_profile_and_recording(tmp_path: Path) -> None:
    frames = make_frames("STN1", "S1", 55)
    table, out, metrics, _ = make_table(tmp_path)
    for f in frames:
        assert table.handle(K1, encode_frame(f), ENC) is None
    live_ref, prof_ref = reference_profile(frames)
    live = [LAYER_DECODER.decode(p) for _, p, _ in out.of_schema(LAYER_SCHEMA)]
    # 5 layers live, the 6th (5 frames) flushed by finish() and published then
    assert live[:5] == live_ref and len(live) == 6 and live[5] == prof_ref.layers[5]
    assert profiles_of(out)["raw_ins"] == prof_ref
    statuses = [STATUS_DECODER.decode(p) for _, p, _ in out.of_schema(STATUS_SCHEMA)]
    assert [s.last_seq for s in statuses[:54]] == list(range(54))
    assert statuses[-1].state == "finished" and statuses[-1].finish_reason == "end_of_flight"
    assert metrics.value("inswind_frames_accepted_total") == 55
    assert metrics.value("inswind_sessions_active") == 0
    fdir = tmp_path / "STN1" / "S1" / str(frames[0].t_ns)
    assert json.loads((fdir / "finished.json").read_text())["last_seq"] == 54
    rec = read_flight(next(fdir.glob("seg-*.mcap")))
    assert rec.complete and rec.frames == frames
    assert PROFILE_DECODER.decode((fdir / "profile.raw_ins.json").read_bytes()) == prof_ref


def test_each_reason_is_counted_and_state_untouched(tmp_path: Path) -> None:
    frames = make_frames("STN1", "S1", 30)
    table, out, metrics, log = make_table(tmp_path)
    for f in frames[:10]:
        table.handle(K1, encode_frame(f), ENC)
    good = msgspec.to_builtins(frames[10])

    def js(d: dict) -> bytes:
        return json.dumps(d, separators=(",", ":")).encode()

    cases = [
        (b"\xff\x00garbage", ENC, K1, "undecodable"),
        (b"{" * 10, ENC, K1, "undecodable"),
        (b"x" * (MAX_PAYLOAD_BYTES + 1), ENC, K1, "oversize"),
        (js({k: v for k, v in good.items() if k != "p_pa"}), ENC, K1, "schema"),
        (js({**good, "extra": 1}), ENC, K1, "schema"),
        (js({**good, "schema_version": 2}), ENC, K1, "version"),
        (js(good).replace(b'"p_pa":' + json.dumps(good["p_pa"]).encode(), b'"p_pa":1e999'),
         ENC, K1, NONFINITE),
        (js(good).replace(b'"temp_k":288.0', b'"temp_k":NaN'), ENC, K1, "undecodable"),
        (js({**good, "p_pa": 5e6}), ENC, K1, "implausible"),
        (encode_frame(frames[9]), ENC, K1, "duplicate"),
        (encode_frame(frames[3]), ENC, K1, "out_of_order"),
        (js({**good, "t_ns": frames[9].t_ns}), ENC, K1, "time_backwards"),
        (js({**good, "seq": 10 + 200_000}), ENC, K1, "implausible"),
        (js({**good, "t_ns": good["t_ns"] + 10**13}), ENC, K1, "implausible"),
        (encode_frame(frames[10]), "text/plain", K1, "encoding"),
        (encode_frame(frames[10]), "application/json;inswind.LayerWind", K1, "encoding"),
        (encode_frame(frames[10]), None, K1, "encoding"),
        (encode_frame(frames[10]), ENC, keys.telemetry_key("STN1", "OTHER"), "key_mismatch"),
        (encode_frame(frames[10]), ENC, "inswind/v1/telemetry/STN1/S1/x", "bad_key"),
        (encode_frame(frames[10]), ENC, "inswind/v1/telemetry/ST N/S1", "bad_key"),
    ]
    for payload, enc, key, reason in cases:
        assert table.handle(key, payload, enc) == reason, reason
    for f in frames[10:]:
        assert table.handle(K1, encode_frame(f), ENC) is None
    counts = metrics.rejected_by_reason()
    expected: dict[str, int] = {}
    for *_, reason in cases:
        expected[reason] = expected.get(reason, 0) + 1
    assert {k: v for k, v in counts.items() if v} == expected
    assert set(expected) <= set(SERVICE_REJECT_REASONS)
    _, prof_ref = reference_profile(frames)
    assert profiles_of(out)["raw_ins"] == prof_ref
    final = STATUS_DECODER.decode(out.of_schema(STATUS_SCHEMA)[-1][1])
    assert sum(final.rejected.values()) == sum(v for k, v in expected.items()
                                               if k not in ("key_mismatch", "bad_key"))
    assert log.events("frame_rejected")


def test_gap_is_accepted_and_counted(tmp_path: Path) -> None:
    frames = make_frames("STN1", "S1", 20)
    kept = frames[:5] + frames[8:]
    table, out, metrics, _ = make_table(tmp_path)
    for f in kept:
        assert table.handle(K1, encode_frame(f), ENC) is None
    final = STATUS_DECODER.decode(out.of_schema(STATUS_SCHEMA)[-1][1])
    assert (final.gaps, final.missing_frames, final.frames_accepted) == (1, 3, 17)
    assert metrics.value("inswind_frames_missing_total") == 3
    assert sum(metrics.rejected_by_reason().values()) == 0


def test_silence_ends_flight_and_stragglers_are_rejected(tmp_path: Path) -> None:
    clock = Clock()
    frames = make_frames("STN1", "S1", 30, end=False)
    table, out, metrics, _ = make_table(tmp_path, limits=SessionLimits(silence_timeout_s=5.0),
                                        clock=clock)
    for f in frames[:12]:
        clock.t += 1_000_000_000
        table.handle(K1, encode_frame(f), ENC)
    clock.t += 4_000_000_000
    table.tick()
    assert FlightKey("STN1", "S1") in table.sessions
    clock.t += 2_000_000_000
    table.tick()
    assert not table.sessions
    assert profiles_of(out)["raw_ins"] == reference_profile(frames[:12])[1]
    assert metrics.value("inswind_sessions_finished_total", {"reason": "silence"}) == 1
    assert table.handle(K1, encode_frame(frames[11]), ENC) == "duplicate"
    assert table.handle(K1, encode_frame(frames[5]), ENC) == "out_of_order"
    # a later frame starts a new flight (new flight id and recording directory)
    assert table.handle(K1, encode_frame(frames[20]), ENC) is None
    assert table.sessions[FlightKey("STN1", "S1")].flight_id == str(frames[20].t_ns)


def test_failing_estimator_is_isolated(tmp_path: Path) -> None:
    def factory(frame: TelemetryFrame):
        fail = 7 if frame.sonde_id == "BAD" else None
        return [FakeEstimator("raw_ins", frame, fail_at_seq=fail), FakeEstimator("fgo", frame)]

    table, out, metrics, log = make_table(tmp_path, factory=factory)
    good = make_frames("STN1", "S1", 40, seed=1)
    bad = make_frames("STN1", "BAD", 40, seed=2)
    kb = keys.telemetry_key("STN1", "BAD")
    for g, b in zip(good, bad, strict=True):
        assert table.handle(K1, encode_frame(g), ENC) is None
        assert table.handle(kb, encode_frame(b), ENC) is None  # still recorded
    profs = [PROFILE_DECODER.decode(p) for k, p, _ in out.of_schema(PROFILE_SCHEMA)]
    got = {(p.sonde_id, p.estimator): p for p in profs}
    assert got[("S1", "raw_ins")] == reference_profile(good, "raw_ins")[1]
    assert got[("S1", "fgo")] == reference_profile(good, "fgo")[1]
    assert got[("BAD", "fgo")] == reference_profile(bad, "fgo")[1]  # the other estimator goes on
    assert ("BAD", "raw_ins") not in got
    assert metrics.value("inswind_estimator_errors_total", {"estimator": "raw_ins"}) == 1
    assert log.events("estimator_failed")[0]["flight"] == "STN1/BAD"
    fdir = tmp_path / "STN1" / "BAD" / str(bad[0].t_ns)
    assert len(read_flight(next(fdir.glob("seg-*.mcap"))).frames) == 40


def test_factory_failure_fails_only_that_flight(tmp_path: Path) -> None:
    def factory(frame: TelemetryFrame):
        if frame.sonde_id == "BAD":
            raise ValueError("no such sonde type")
        return make_fake(["raw_ins"], frame)

    table, out, metrics, _ = make_table(tmp_path, factory=factory)
    good, bad = make_frames("STN1", "S1", 20), make_frames("STN1", "BAD", 20)
    for g, b in zip(good, bad, strict=True):
        table.handle(keys.telemetry_key("STN1", "BAD"), encode_frame(b), ENC)
        table.handle(K1, encode_frame(g), ENC)
    assert profiles_of(out)["raw_ins"] == reference_profile(good)[1]
    st_bad = [STATUS_DECODER.decode(p) for k, p, _ in out.of_schema(STATUS_SCHEMA)
              if k.endswith("/BAD")]
    assert st_bad[-1].state == "failed" and "no such sonde type" in (st_bad[-1].error or "")
    assert metrics.value("inswind_sessions_failed_total") == 1


@pytest.mark.parametrize("cut", [1, 17, 39])
def test_resume_after_crash_equals_uninterrupted(tmp_path: Path, cut: int) -> None:
    frames = make_frames("STN1", "S1", 45)
    table, out1, _, _ = make_table(tmp_path)
    for f in frames[:cut]:
        table.handle(K1, encode_frame(f), ENC)
    # "crash": the table is abandoned, its write-ahead segment never finished
    store = FlightStore(tmp_path, "t")
    (key, fid), = store.unfinished()
    stored = store.read_flight_frames(key, fid)
    assert stored.frames == frames[:cut]
    table2, out2, metrics2, _ = make_table(tmp_path)
    table2.resume(stored)
    # the receiver re-sends from its last ack: the overlap is rejected as duplicates
    for f in frames[max(0, cut - 3):]:
        table2.handle(K1, encode_frame(f), ENC)
    assert profiles_of(out2)["raw_ins"] == reference_profile(frames)[1]
    assert metrics2.rejected_by_reason()["duplicate"] == 1
    assert metrics2.rejected_by_reason()["out_of_order"] == min(3, cut) - 1
    live1 = [LAYER_DECODER.decode(p) for _, p, _ in out1.of_schema(LAYER_SCHEMA)]
    replayed = [LAYER_DECODER.decode(p) for _, p, a in out2.of_schema(LAYER_SCHEMA)
                if json.loads(a)["replay"]]
    assert replayed == live1  # idempotent republish: same (kind, index) and values
    all_frames = store.read_flight_frames(key, fid).frames
    assert all_frames == frames and len(store.segments(key, fid)) == 2


def test_resume_of_recorded_end_of_flight_finishes(tmp_path: Path) -> None:
    frames = make_frames("STN1", "S1", 25)
    store = FlightStore(tmp_path, "t")
    seg = store.open_segment(FlightKey("STN1", "S1"), str(frames[0].t_ns))
    for f in frames:
        seg.append(f.t_ns, encode_frame(f))  # killed after recording, before processing
    table, out, _, _ = make_table(tmp_path)
    (key, fid), = store.unfinished()
    table.resume(store.read_flight_frames(key, fid))
    assert profiles_of(out)["raw_ins"] == reference_profile(frames)[1]
    assert store.is_finished(key, fid) and not store.unfinished()


# ----------------------------------------------------------------------------- fuzzing
_GOOD = make_frames("STN1", "S1", 1)[0]
_GOOD_D = msgspec.to_builtins(_GOOD)
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
    max_leaves=12)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=3000))
def test_fuzz_decode_bytes(data: bytes) -> None:
    try:
        frame = decode_frame(data)
    except FrameRejected as rej:
        assert rej.reason in REJECT_REASONS
    else:
        assert isinstance(frame, TelemetryFrame)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(_GOOD_D)), json_values, st.booleans())
def test_fuzz_decode_mutated_fields(field: str, value: object, delete: bool) -> None:
    d = dict(_GOOD_D)
    if delete:
        d.pop(field)
    else:
        d[field] = value
    try:
        frame = decode_frame(json.dumps(d).encode())
    except FrameRejected as rej:
        assert rej.reason in REJECT_REASONS
    else:  # whatever got through must satisfy the contract again after a round trip
        assert decode_frame(encode_frame(frame)) == frame


def _adversarial(draw, good: list[TelemetryFrame], i: int) -> tuple[str, bytes, str | None, str]:
    """One malformed/adversarial sample given that good[:i] were sent (i >= 1)."""
    nxt = msgspec.to_builtins(good[min(i, len(good) - 1)])
    kind = draw(st.sampled_from(["bytes", "mutate", "replay", "backwards", "nan", "implausible",
                                 "version", "extra", "missing", "encoding", "mismatch",
                                 "oversize", "badkey"]))
    if kind == "bytes":
        return K1, draw(st.binary(max_size=200)), ENC, "?"
    if kind == "mutate":
        fld = draw(st.sampled_from(["imu", "station", "mag_b_ut", "p_pa", "seq", "t_ns"]))
        return K1, json.dumps({**nxt, fld: draw(st.text(max_size=5))}).encode(), ENC, "schema"
    if kind == "replay":
        j = draw(st.integers(0, i - 1))
        return K1, encode_frame(good[j]), ENC, "duplicate" if j == i - 1 else "out_of_order"
    if kind == "backwards":
        return K1, json.dumps({**nxt, "t_ns": good[i - 1].t_ns - draw(st.integers(0, 10**9))}
                              ).encode(), ENC, "time_backwards"
    if kind == "nan":
        return K1, json.dumps({**nxt, "p_pa": float("inf")}).replace("Infinity", "1e999"
                                                                     ).encode(), ENC, NONFINITE
    if kind == "implausible":
        return K1, json.dumps({**nxt, "p_pa": draw(st.floats(2e5, 1e12))}).encode(), ENC, \
            "implausible"
    if kind == "version":
        return K1, json.dumps({**nxt, "schema_version": draw(st.integers(2, 99))}).encode(), \
            ENC, "version"
    if kind == "extra":
        return K1, json.dumps({**nxt, "zz_extra": 1}).encode(), ENC, "schema"
    if kind == "missing":
        fld = draw(st.sampled_from(["imu", "station", "mag_b_ut", "p_pa", "seq", "t_ns"]))
        return K1, json.dumps({k: v for k, v in nxt.items() if k != fld}).encode(), ENC, "schema"
    if kind == "encoding":
        return K1, json.dumps(nxt).encode(), draw(st.sampled_from(
            [None, "text/plain", "application/json;inswind.Status", "zenoh/bytes"])), "encoding"
    if kind == "mismatch":
        return keys.telemetry_key("STN1", "S2"), json.dumps(nxt).encode(), ENC, "key_mismatch"
    if kind == "oversize":
        return K1, b" " * (MAX_PAYLOAD_BYTES + 1 + draw(st.integers(0, 100))), ENC, "oversize"
    return "inswind/v1/telemetry/STN1/S1/extra", json.dumps(nxt).encode(), ENC, "bad_key"


GOOD_FLIGHT = make_frames("STN1", "S1", 120, seed=11)
_, GOOD_PROFILE = reference_profile(GOOD_FLIGHT)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                 HealthCheck.data_too_large])
@given(st.data())
def test_fuzz_session_with_adversarial_interleaving(tmp_path_factory, data) -> None:
    root = tmp_path_factory.mktemp("fuzz")
    table, out, metrics, _ = make_table(root)
    assert table.handle(K1, encode_frame(GOOD_FLIGHT[0]), ENC) is None
    sent_bad = 0
    tally: dict[str, int] = {}
    for i, frame in enumerate(GOOD_FLIGHT[1:], start=1):
        for _ in range(data.draw(st.integers(0, 4), label="n_bad")):
            key, payload, enc, expect = _adversarial(data.draw, GOOD_FLIGHT, i)
            reason = table.handle(key, payload, enc)
            assert reason is not None
            if expect != "?":
                assert reason == expect
            tally[reason] = tally.get(reason, 0) + 1
            sent_bad += 1
        assert table.handle(K1, encode_frame(frame), ENC) is None
    assert profiles_of(out)["raw_ins"] == GOOD_PROFILE
    counts = metrics.rejected_by_reason()
    assert sum(counts.values()) == sent_bad
    assert {k: v for k, v in counts.items() if v} == tally
    assert metrics.value("inswind_frames_accepted_total") == len(GOOD_FLIGHT)


def test_thousands_of_adversarial_frames(tmp_path: Path) -> None:
    """3000 adversarial samples (seeded, deterministic) interleaved with one good flight."""
    import random

    rnd = random.Random(5)
    table, out, metrics, _ = make_table(tmp_path)

    good = GOOD_FLIGHT
    table.handle(K1, encode_frame(good[0]), ENC)
    n_bad = 0
    for i, frame in enumerate(good[1:], start=1):
        for _ in range(25):
            nxt = msgspec.to_builtins(good[i])
            r = rnd.random()
            if r < 0.2:
                payload = bytes(rnd.getrandbits(8) for _ in range(rnd.randint(0, 300)))
            elif r < 0.4:
                payload = encode_frame(good[rnd.randint(0, i - 1)])
            elif r < 0.6:
                raw = bytearray(encode_frame(good[i]))
                for _ in range(rnd.randint(1, 5)):  # flip bytes in the next good frame
                    raw[rnd.randrange(len(raw))] = rnd.getrandbits(8)
                payload = bytes(raw)
                if payload == encode_frame(good[i]):
                    continue
                try:  # a flip may leave a valid but different frame: that would be forged
                    f2 = decode_frame(payload)  # data, which only authentication can stop
                    if f2.seq >= i and f2.t_ns > good[i - 1].t_ns:
                        continue
                except FrameRejected:
                    pass
            elif r < 0.8:
                nxt["t_ns"] = good[i - 1].t_ns
                payload = json.dumps(nxt).encode()
            else:
                nxt["imu"]["dt_s"] = rnd.choice([0.0, -1.0, 5.0, 1e308])
                payload = json.dumps(nxt).encode()
            assert table.handle(K1, payload, ENC) is not None
            n_bad += 1
        table.handle(K1, encode_frame(frame), ENC)
    assert n_bad > 2500
    assert sum(metrics.rejected_by_reason().values()) == n_bad
    assert profiles_of(out)["raw_ins"] == GOOD_PROFILE


# ------------------------------------------------------------------ sonde types, finals
def _typed(frames: list[TelemetryFrame], sonde_type: str | None) -> list[TelemetryFrame]:
    return [msgspec.structs.replace(f, sonde_type=sonde_type) for f in frames]


def _last_status(out: ListOutbox, sonde: str):
    return [STATUS_DECODER.decode(p) for k, p, _ in out.of_schema(STATUS_SCHEMA)
            if k.endswith(f"/{sonde}")][-1]


def test_sonde_types_configure_each_flight_and_unknown_gets_default(tmp_path: Path) -> None:
    cfg_file = tmp_path / "s.toml"
    cfg_file.write_text(
        '[service]\nestimators = ["raw_ins", "fgo"]\n'
        '[sonde_types.T-TAC]\nsensor_preset = "tactical"\ncalibration = "ground_calibrated"\n'
        '[sonde_types.T-IND]\nsensor_preset = "industrial"\nwind_prior = true\n'
        'final_batch = []\n')
    cfg = load_config(cfg_file, env={})
    table = SessionTable(FlightStore(tmp_path / "rec", "t"), factory_from_config(cfg),
                         ListOutbox(), Metrics(), ListLogger(), SessionLimits(), "t",
                         final_runner=inline_final_runner)
    out = table.outbox
    cases = {"A": "T-TAC", "B": "T-IND", "C": "NO-SUCH-TYPE", "D": None}
    for sonde, stype in cases.items():
        for f in _typed(make_frames("STN1", sonde, 3, end=False), stype):
            assert table.handle(keys.telemetry_key("STN1", sonde), encode_frame(f), ENC) is None
    got = {}
    for sonde in cases:
        raw, fgo = table.sessions[FlightKey("STN1", sonde)].estimators
        got[sonde] = (raw.config.sensor_suite, raw.config.calibration, fgo.cfg.sensor_suite,
                      fgo.cfg.calibration, fgo.cfg.graph.wind_prior, fgo.cfg.mode)
    assert got["A"] == ("tactical", "ground_calibrated", "tactical", "ground_calibrated",
                        False, "fixed_lag")
    assert got["B"] == ("industrial", "none", "industrial", "none", True, "fixed_lag")
    # the stated default (SondeTypeOptions): the paper's parts, nothing calibrated
    assert got["C"] == got["D"] == ("paper", "none", "paper", "none", False, "fixed_lag")
    status = {s: _last_status(out, s) for s in cases}  # type: ignore[arg-type]
    assert [(status[s].sonde_type, status[s].sonde_config) for s in cases] == [
        ("T-TAC", "T-TAC"), ("T-IND", "T-IND"), ("NO-SUCH-TYPE", "default"), (None, "default")]
    # the final batch: the factor graph of A (and of the default), none for B
    finals = {s: table.sessions[FlightKey("STN1", s)].final for s in cases}
    assert finals["B"] is None
    assert finals["A"] is not None and finals["A"].estimators == ("fgo",)
    assert finals["A"].options.fgo_mode == "batch"
    assert finals["A"].options.sensor_preset == "tactical"
    assert finals["C"] is not None and finals["C"].options.sensor_preset == "paper"


def batch_fake(names: list[str], frame: TelemetryFrame, options: object) -> list[FakeEstimator]:
    """A final-profile factory whose layers differ from the live ones (20 frames, not 10),
    so a test can tell the recomputed final from the live ``finish()`` profile."""
    if options == "explode":
        raise RuntimeError("batch solver exploded")
    return [FakeEstimator(n, frame, every=20) for n in names]


def _final_table(root: Path, options: object = "ok"):
    from inswind.service.finals import FinalSpec
    from inswind.service.sessions import FlightPlan

    spec = FinalSpec(("fgo",), f"{__name__}:batch_fake", options)

    def factory(frame: TelemetryFrame) -> FlightPlan:
        return FlightPlan(make_fake(["raw_ins", "fgo"], frame), sonde_config="default",
                          final=spec)

    out, metrics, log = ListOutbox(), Metrics(), ListLogger()
    table = SessionTable(FlightStore(root, "t"), factory, out, metrics, log, SessionLimits(),
                         "t", final_runner=inline_final_runner)
    return table, out, metrics, log


def test_final_profile_is_the_batch_of_the_recording_and_live_layers_provisional(
        tmp_path: Path) -> None:
    frames = make_frames("STN1", "S1", 55)
    table, out, _, log = _final_table(tmp_path)
    for f in frames:
        assert table.handle(K1, encode_frame(f), ENC) is None
    profs = profiles_of(out)
    # raw_ins keeps its live finish(); fgo's final is the recomputation (every 20 frames)
    assert profs["raw_ins"] == reference_profile(frames, "raw_ins")[1]
    batch_ref = FakeEstimator("fgo", frames[0], every=20)
    for f in frames:
        batch_ref.push(f)
    assert profs["fgo"] == batch_ref.finish() and len(profs["fgo"].layers) == 3
    # the live fgo layers (every 10 frames, 6 with the flushed one) are provisional
    live = [(LAYER_DECODER.decode(p), json.loads(a)) for k, p, a in out.of_schema(LAYER_SCHEMA)]
    fgo_live = [(lw, a) for lw, a in live if lw.estimator == "fgo"]
    assert len(fgo_live) == 6 and all(a["provisional"] for _, a in fgo_live)
    assert not any(a["provisional"] for lw, a in live if lw.estimator == "raw_ins")
    assert fgo_live[0][0] == reference_profile(frames, "fgo")[1].layers[0]
    fdir = tmp_path / "STN1" / "S1" / str(frames[0].t_ns)
    assert PROFILE_DECODER.decode((fdir / "profile.fgo.json").read_bytes()) == profs["fgo"]
    assert json.loads((fdir / "finished.json").read_text())["estimators"] == ["fgo", "raw_ins"]
    assert _last_status(out, "S1").state == "finished"
    ev = log.events("session_finished")[0]
    assert ev["final_frames"] == 55 and ev["final_delay_s"] >= 0
    got = dict(table.profiles(lambda k: "/fgo/" in k))  # a query answers the final too
    assert PROFILE_DECODER.decode(got[keys.profile_key("fgo", "STN1", "S1")]) == profs["fgo"]


def test_failed_final_publishes_the_live_profile_flagged(tmp_path: Path) -> None:
    frames = make_frames("STN1", "S1", 30)
    table, out, metrics, log = _final_table(tmp_path, options="explode")
    for f in frames:
        table.handle(K1, encode_frame(f), ENC)
    prof = profiles_of(out)["fgo"]
    live_ref = reference_profile(frames, "fgo")[1]
    assert prof.layers == live_ref.layers and prof.finished
    assert "batch solver exploded" in str(prof.diagnostics["final_error"])
    assert metrics.value("inswind_estimator_errors_total", {"estimator": "final"}) == 1
    assert log.events("final_failed") and _last_status(out, "S1").state == "finished"


def test_final_pool_runs_in_a_niced_worker_process(tmp_path: Path) -> None:
    import os

    from inswind.service.finals import FinalJob, FinalPool, FinalSpec

    frames = make_frames("STN1", "S1", 25)
    store = FlightStore(tmp_path, "t")
    seg = store.open_segment(FlightKey("STN1", "S1"), str(frames[0].t_ns))
    for f in frames:
        seg.append(f.t_ns, encode_frame(f))
    seg.close()
    pool = FinalPool(1, nice=3)
    try:
        assert pool.warm_up().result(timeout=120) != os.getpid()  # another process
        assert pool.worker_nice() == os.nice(0) + 3
        job = FinalJob(str(tmp_path), "t", "STN1", "S1", str(frames[0].t_ns),
                       FinalSpec(("fgo",), "service_fakes:make_fake", None))
        res = pool.submit(job).result(timeout=120)
    finally:
        pool.shutdown()
    assert res.frames == 25
    assert PROFILE_DECODER.decode(res.profiles["fgo"]) == reference_profile(frames, "fgo")[1]


def test_final_not_started_in_time_falls_back_to_the_live_profile(tmp_path: Path) -> None:
    from concurrent.futures import Future

    from inswind.service.finals import FinalSpec
    from inswind.service.sessions import FlightPlan

    queued: list[Future] = []

    def never_started(job):  # a pool whose worker is busy with other flights' finals
        fut: Future = Future()
        queued.append(fut)
        return fut

    spec = FinalSpec(("fgo",), f"{__name__}:batch_fake", "ok")
    clock = Clock()
    out, metrics, log = ListOutbox(), Metrics(), ListLogger()
    table = SessionTable(
        FlightStore(tmp_path, "t"),
        lambda f: FlightPlan(make_fake(["fgo"], f), "default", spec), out, metrics, log,
        SessionLimits(final_timeout_s=240.0), "t", clock_ns=clock, final_runner=never_started)
    frames = make_frames("STN1", "S1", 30)
    for f in frames:
        table.handle(K1, encode_frame(f), ENC)
    assert len(queued) == 1 and not profiles_of(out)
    assert _last_status(out, "S1").state == "finishing"
    clock.t += 239 * 10**9
    table.tick()
    assert not profiles_of(out) and not queued[0].cancelled()
    clock.t += 2 * 10**9
    table.tick()
    assert queued[0].cancelled()
    prof = profiles_of(out)["fgo"]
    assert prof.layers == reference_profile(frames, "fgo")[1].layers
    assert "not started within 240 s" in str(prof.diagnostics["final_error"])
    assert _last_status(out, "S1").state == "finished"


def test_hosted_estimators_give_the_local_results(tmp_path: Path, monkeypatch) -> None:
    from inswind.service.estimation import EstimatorHost

    monkeypatch.setenv("FAKE_FAIL_SONDE", "BAD")  # inherited by the host process
    monkeypatch.setenv("FAKE_FAIL_SEQ", "12")
    host = EstimatorHost()
    try:
        factory = lambda f: host.open("service_fakes:make_fake", ["raw_ins", "fgo"], f, None)  # noqa: E731
        table, out, metrics, _ = make_table(tmp_path, factory=factory)
        good, bad = make_frames("STN1", "S1", 55, seed=1), make_frames("STN1", "BAD", 30, seed=2)
        kb = keys.telemetry_key("STN1", "BAD")
        for j, g in enumerate(good):
            assert table.handle(K1, encode_frame(g), ENC) is None
            if j < len(bad):
                assert table.handle(kb, encode_frame(bad[j]), ENC) is None
        got = {(p.sonde_id, p.estimator): p for p in
               (PROFILE_DECODER.decode(d) for _, d, _ in out.of_schema(PROFILE_SCHEMA))}
        for name in ("raw_ins", "fgo"):
            live_ref, prof_ref = reference_profile(good, name)
            assert got[("S1", name)] == prof_ref
            live = [LAYER_DECODER.decode(p) for k, p, _ in out.of_schema(LAYER_SCHEMA)
                    if k == keys.winds_key(name, "STN1", "S1")]
            assert live == list(prof_ref.layers)  # each layer once, in order, none lost
        assert not any(s == "BAD" for s, _ in got)  # both failed in the host at seq 12
        assert metrics.value("inswind_estimator_errors_total", {"estimator": "fgo"}) == 1
        assert _last_status(out, "BAD").state == "failed"
        # resume through the host: the replayed layers are published as replays
        frames = make_frames("STN1", "S2", 35, seed=3)
        k2 = keys.telemetry_key("STN1", "S2")
        for f in frames[:25]:
            table.handle(k2, encode_frame(f), ENC)
        for est in table.sessions[FlightKey("STN1", "S2")].estimators:
            est.drain()  # the host has run every frame sent: its snapshot is current
        snap = dict(table.profiles(lambda k: k.endswith("/fgo/STN1/S2")))  # never waits
        prof = PROFILE_DECODER.decode(snap[keys.profile_key("fgo", "STN1", "S2")])
        assert not prof.finished and len(prof.layers) == 2
        store = FlightStore(tmp_path, "t")
        stored = store.read_flight_frames(FlightKey("STN1", "S2"), str(frames[0].t_ns))
        table2, out2, _, _ = make_table(tmp_path, factory=factory)
        table2.resume(stored)
        replayed = [LAYER_DECODER.decode(p) for _, p, a in out2.of_schema(LAYER_SCHEMA)
                    if json.loads(a)["replay"]]
        assert len(replayed) == 2 * 2  # two layers of 10 frames, two estimators
        for f in frames[25:]:
            table2.handle(k2, encode_frame(f), ENC)
        assert profiles_of(out2)["fgo"] == reference_profile(frames, "fgo")[1]
        table.close()
    finally:
        host.close()


def test_final_of_a_real_flight_is_the_factor_graph_batch_of_its_recording(
        tmp_path: Path) -> None:
    from inswind.estimators.registry import EstimatorOptions, make_estimators
    from inswind.scenarios.replay import replay
    from inswind.scenarios.simulate import simulate_scenario
    from inswind.service.finals import FinalJob, FinalSpec, run_final
    from inswind.service.messages import encode

    frames = simulate_scenario("calm_short", 1, duration_s=200.0).frames  # 80 s of ascent
    store = FlightStore(tmp_path, "t")
    key = FlightKey(frames[0].station_id, frames[0].sonde_id)
    seg = store.open_segment(key, str(frames[0].t_ns))
    for f in frames:
        seg.append(f.t_ns, encode_frame(f))
    seg.close()
    opts = EstimatorOptions(fgo_mode="batch")
    res = run_final(FinalJob(str(tmp_path), "t", key.station, key.sonde, str(frames[0].t_ns),
                             FinalSpec(("fgo",), "inswind.estimators.registry:make_estimators",
                                       opts)))
    final = PROFILE_DECODER.decode(res.profiles["fgo"])
    assert final.finished and final.diagnostics["mode"] == "batch" and final.layers
    direct = replay(frames, make_estimators(["fgo"], frames[0], opts))["fgo"]
    assert final == PROFILE_DECODER.decode(encode(direct))  # (wall-clock timings dropped)
