"""Fuzzing of the estimator core and of the node's message path (issue 7).

Core (no ROS): :class:`AttitudeEstimator.update` is fed hypothesis-generated streams with NaN,
±Inf, 1e30, subnormal and zero values in every field, stamps that repeat, go backwards by
1 µs … 10 s, jump forwards, or are themselves non-finite, and good and bad samples alternating.
Invariants after every sample: no exception, the quaternion is finite and unit, the covariance
finite; every outcome is counted exactly once under its own reason and a rejected sample leaves
the state untouched; after the abuse, 2 s of clean level data bring the inclination error
below 1°.

Node: the same kind of abuse as serialized Imu messages through the node's raw-message handler
in-process (``ros_codec`` decode → node handler), then a smaller set over real DDS (frame_id
changes mid-stream, non-finite covariances, covariance −1 markers): every published quaternion
finite and unit, every rejection counted in ``/diagnostics`` under its reason.
"""

from __future__ import annotations

import math

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from helpers.dds import spin_until
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.outcome import REJECTION_REASONS, Outcome
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.ros.diagnostics import REASONS
from attitude_estimator.ros.node import AttitudeEstimatorNode

G = 9.80665
RATE_HZ = 200.0
BAD = [math.nan, math.inf, -math.inf, 1e30, -1e30, 1e308, 5e-324, -5e-324, 1e-310, 0.0, -0.0]
REJECTIONS = {Outcome(r) for r in REJECTION_REASONS}

weird = st.one_of(st.sampled_from(BAD), st.floats(allow_nan=True, allow_infinity=True))
# corrupted beyond any physical reading: non-finite, huge, subnormal, zero
absurd = st.one_of(st.sampled_from(BAD), st.floats(min_value=1e3), st.floats(max_value=-1e3))
gyro_field = st.one_of(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), weird)
accel_field = st.one_of(st.floats(-30.0, 30.0), st.floats(-30.0, 30.0), weird)
step = st.one_of(
    st.just(1.0 / RATE_HZ), st.just(1.0 / RATE_HZ), st.just(0.0),
    st.sampled_from([-1e-6, -1e-3, -0.1, -0.999, -1.001, -3.0, -10.0, -1e6]),  # backwards
    st.sampled_from([0.099, 0.101, 0.5, 1.0, 60.0, 1e3, 1e6]),  # forward gaps
    st.floats(-12.0, 12.0),
)
stamp_override = st.one_of(st.none(), st.none(), st.none(), st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e30, 0.0, -0.0, -1.0, 5e-324]))
sample = st.tuples(step, stamp_override, gyro_field, gyro_field, gyro_field,
                   accel_field, accel_field, accel_field)
# Malformed only: each vector is either what a level, still sensor reads (with noise) or a
# corrupted one: a component non-finite or huge, or (accel) a zero / subnormal vector.
CORRUPT = [math.nan, math.inf, -math.inf, 1e30, -1e30, 1e308, -1e308]
noise = st.floats(-0.01, 0.01)
still_gyro = st.tuples(noise, noise, noise)
still_accel = st.tuples(noise, noise, st.floats(G - 0.1, G + 0.1))


@st.composite
def corrupted(draw, vector: st.SearchStrategy) -> tuple[float, float, float]:
    v = list(draw(vector))
    v[draw(st.integers(0, 2))] = draw(st.sampled_from(CORRUPT))
    return (v[0], v[1], v[2])


tiny = st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 1e-310])
gyro_vector = st.one_of(still_gyro, still_gyro, corrupted(still_gyro))
accel_vector = st.one_of(still_accel, still_accel, corrupted(still_accel),
                         st.tuples(tiny, tiny, tiny))
malformed_sample = st.builds(lambda dt, o, g, a: (dt, o, *g, *a), step, stamp_override,
                             gyro_vector, accel_vector)


def inclination_deg(q: tuple[float, float, float, float]) -> float:
    """Tilt of the sensor from level, degrees: 2·arccos(√(w² + z²)) (BROAD metric vs level)."""
    w, _, _, z = q
    return math.degrees(2.0 * math.acos(min(1.0, math.sqrt(w * w + z * z))))


def check_state(est: AttitudeEstimator) -> None:
    q = est.quaternion
    assert len(q) == 4 and all(math.isfinite(v) for v in q), q
    assert abs(math.sqrt(sum(v * v for v in q)) - 1.0) < 1e-9, q
    cov = est.covariance()
    assert cov.shape == (3, 3)
    assert all(math.isfinite(v) for v in cov.ravel()), cov


def feed(est: AttitudeEstimator, stamp: float, *values: float) -> Outcome:
    """One update with every invariant checked around it."""
    before_q, before_init = est.quaternion, est.initialised
    before = dict(est.counts)
    outcome = est.update(stamp, *values)
    assert isinstance(outcome, Outcome)
    after = est.counts
    changed = {k: after.get(k, 0) - before.get(k, 0) for k in set(after) | set(before)}
    assert {k: v for k, v in changed.items() if v} == {outcome.value: 1}, (outcome, changed)
    if outcome in REJECTIONS:
        assert not outcome.accepted
        assert est.quaternion == before_q and est.initialised == before_init
    else:
        assert outcome.accepted and est.initialised
    check_state(est)
    return outcome


def recover(est: AttitudeEstimator, start: float, seconds: float = 2.0) -> float:
    """Clean level data (gyro 0, accel (0, 0, g)) for ``seconds``; returns final tilt, deg."""
    n = int(seconds * RATE_HZ)
    for k in range(1, n + 1):
        feed(est, start + k / RATE_HZ, 0.0, 0.0, 0.0, 0.0, 0.0, G)
    return inclination_deg(est.quaternion)


def run_stream(est: AttitudeEstimator, samples: list) -> float:
    """Feed a fuzzed stream; returns the stamp at which clean data may continue."""
    clock, latest = 1000.0, 1000.0
    for dt, override, *values in samples:
        if override is None:
            clock += dt
            stamp = clock
        else:
            stamp = override
        if math.isfinite(stamp) and abs(stamp) < 1e15:
            latest = max(latest, stamp)
        feed(est, stamp, *values)
    return latest + 1.0 / RATE_HZ


@pytest.mark.slow
@pytest.mark.parametrize("use_ekf", [True, False])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples=st.lists(malformed_sample, max_size=60))
@example(samples=[(0.005, 1e30, 0.0, 0.0, 0.0, 0.0, 0.0, 9.75),  # initialised at t = 1e30,
                  (0.005, None, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),  # back: held (zero accel),
                  (0.005, None, 0.0, 0.0, 0.0, 1e308, 0.0, 9.75)])  # confirmed, accel over range
def test_malformed_stream_keeps_invariants_and_recovers(use_ekf: bool, samples: list) -> None:
    """Corrupted samples and abused stamps around still data: invariants, then < 1° in 2 s."""
    est = AttitudeEstimator(EstimatorParameters().replace(use_ekf=use_ekf))
    check_state(est)
    start = run_stream(est, samples)
    tilt = recover(est, start)
    assert tilt < 1.0, tilt  # nothing but corrupted data: even gyro-only must stay level
    assert sum(est.counts.values()) == len(samples) + int(2.0 * RATE_HZ)


@pytest.mark.slow
@pytest.mark.parametrize("use_ekf", [True, False])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples=st.lists(sample, max_size=60))
@example(samples=[(0.005, None, 0.0, 0.0, 0.0, 0.0, 0.0, -G)])  # initialised upside down
@example(samples=[(0.005, None, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (0.005, None, 0.0, 0.0, 0.0,
                                                                0.0, 0.0, -1.0)])
def test_fuzzed_stream_keeps_invariants_and_recovers(use_ekf: bool, samples: list) -> None:
    """Arbitrary values (in-range but wrong ones too, e.g. the sensor 'upside down' for one
    sample) and abused stamps: invariants, then < 1° within 2 s of clean level data."""
    est = AttitudeEstimator(EstimatorParameters().replace(use_ekf=use_ekf))
    check_state(est)
    start = run_stream(est, samples)
    tilt = recover(est, start)
    if use_ekf:  # gyro-only integration cannot level itself; it must only stay valid
        assert tilt < 1.0, tilt
    assert sum(est.counts.values()) == len(samples) + int(2.0 * RATE_HZ)


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(bad=st.lists(st.tuples(st.integers(0, 5), absurd), min_size=1, max_size=40))
def test_alternating_good_and_bad_samples(bad: list) -> None:
    """Good level samples interleaved with samples that have one corrupted field.

    (Physically plausible but wrong readings are motion, not corruption: the stream fuzz above
    covers them with arbitrary rates and specific forces.)"""
    est = AttitudeEstimator(EstimatorParameters())
    t = 50.0
    for field_index, value in bad:
        t += 1.0 / RATE_HZ
        assert feed(est, t, 0.0, 0.0, 0.0, 0.0, 0.0, G).accepted
        t += 1.0 / RATE_HZ
        values = [0.0, 0.0, 0.0, 0.0, 0.0, G]
        values[field_index] = value
        feed(est, t, *values)
    assert recover(est, t + 1.0 / RATE_HZ) < 1.0


def _level(est: AttitudeEstimator, t: float, n: int = 20) -> float:
    """``n`` level samples from ``t``; returns the last stamp fed."""
    stamp = t
    for k in range(n):
        stamp = t + k / RATE_HZ
        assert feed(est, stamp, 0.0, 0.0, 0.0, 0.0, 0.0, G).accepted
    return stamp


@pytest.mark.parametrize(
    ("index", "value", "reason"),
    [(i, v, Outcome.NON_FINITE) for i in range(6) for v in (math.nan, math.inf, -math.inf)]
    + [(i, 1e30, Outcome.RATE_RANGE) for i in range(3)]
    + [(i, -1e30, Outcome.GYRO_ONLY) for i in range(3, 6)],  # the gyro part still propagates
)
def test_each_corrupted_field_is_handled_with_its_reason(index: int, value: float,
                                                         reason: Outcome) -> None:
    est = AttitudeEstimator(EstimatorParameters())
    t = _level(est, 10.0) + 1.0 / RATE_HZ
    values = [0.0, 0.0, 0.0, 0.0, 0.0, G]
    values[index] = value
    assert feed(est, t, *values) is reason
    assert est.counts[reason.value] == 1


@pytest.mark.parametrize("accel", [(0.0, 0.0, 0.0), (5e-324, 0.0, 0.0), (1e-310, -1e-310, 0.0),
                                   (-0.0, 0.0, -0.0)])
def test_zero_and_subnormal_accel_is_gyro_only(accel: tuple[float, float, float]) -> None:
    """A zero specific force (free fall, broken sensor) cannot align the filter, but once
    aligned the sample still propagates with its gyro."""
    est = AttitudeEstimator(EstimatorParameters())
    assert feed(est, 1.0, 0.0, 0.0, 0.0, *accel) is Outcome.ACCEL_ZERO  # nothing to align
    t = _level(est, 2.0) + 1.0 / RATE_HZ
    assert feed(est, t, 0.0, 0.0, 0.0, *accel) is Outcome.GYRO_ONLY


@pytest.mark.parametrize("stamp", [math.nan, math.inf, -math.inf])
def test_non_finite_stamp_rejected(stamp: float) -> None:
    est = AttitudeEstimator(EstimatorParameters())
    _level(est, 2.0)
    assert not feed(est, stamp, 0.0, 0.0, 0.0, 0.0, 0.0, G).accepted


def test_zero_stamp_rejected() -> None:
    est = AttitudeEstimator(EstimatorParameters())
    assert feed(est, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.ZERO_STAMP


@pytest.mark.parametrize("back", [1e-6, 1e-3, 0.1, 0.5, 0.999])
def test_small_backward_step_and_identical_stamp_are_stale(back: float) -> None:
    params = EstimatorParameters()
    assert back < params.time_jump_threshold
    est = AttitudeEstimator(params)
    t = _level(est, 20.0)
    assert feed(est, t, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.STALE_STAMP  # identical
    assert feed(est, t - back, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.STALE_STAMP


@pytest.mark.parametrize("back", [1.001, 2.0, 10.0])
def test_large_backward_jump_resets(back: float) -> None:
    """The first stamp of the jump is held; the next one, continuing from it, confirms."""
    est = AttitudeEstimator(EstimatorParameters())
    t = _level(est, 20.0)
    assert feed(est, t - back, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.HELD
    assert feed(est, t - back + 1.0 / RATE_HZ, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.RESET
    assert recover(est, t - back + 1.0 / RATE_HZ) < 1.0


@pytest.mark.parametrize("gap", [0.11, 1.0, 1e3, 1e9])
def test_forward_gap_reinitialises(gap: float) -> None:
    est = AttitudeEstimator(EstimatorParameters())
    t = _level(est, 20.0)
    assert feed(est, t + gap, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.HELD
    assert feed(est, t + gap + 1.0 / RATE_HZ, 0.0, 0.0, 0.0, 0.0, 0.0, G) is Outcome.GAP
    assert recover(est, t + gap + 1.0 / RATE_HZ) < 1.0


def test_huge_negative_dt_stream_recovers() -> None:
    """A clock that runs backwards for many samples, then forwards again."""
    est = AttitudeEstimator(EstimatorParameters())
    t = _level(est, 100.0)
    for k in range(200):
        feed(est, t - k * 0.05, 0.1, -0.2, 0.3, 1.0, 2.0, G)
    assert recover(est, t + 1.0) < 1.0


def test_tilted_garbage_then_level_recovers() -> None:
    """In-range but wrong data (sensor 'on its side' and spinning) then 2 s of level data."""
    est = AttitudeEstimator(EstimatorParameters())
    t = 5.0
    for k in range(400):
        feed(est, t + k / RATE_HZ, 3.0, -2.0, 1.0, G, 0.0, 0.0)
    assert inclination_deg(est.quaternion) > 10.0
    assert recover(est, t + 400 / RATE_HZ) < 1.0


# ============================================================================ node path
# Serialized Imu messages through AttitudeEstimatorNode.process_imu_bytes (the function both
# the subscription callback and the fast loop call), then over real DDS.

REASONS_KEY = "rejected: {}"
text = st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)),
               max_size=12)
covariance = st.one_of(
    st.just([0.0] * 9), st.just([-1.0] + [0.0] * 8),
    st.lists(st.one_of(st.floats(-1.0, 1.0), weird), min_size=9, max_size=9))


@st.composite
def imu_spec(draw) -> dict:
    """Fields of one Imu message (stamp as a step of the stream's clock, or an override)."""
    return {
        "step": draw(step), "override_ns": draw(st.one_of(
            st.none(), st.none(), st.none(), st.none(),
            st.sampled_from([0, 1, 2**31 * 1_000_000_000 - 1]))),
        "gyro": draw(st.tuples(gyro_field, gyro_field, gyro_field)),
        "accel": draw(st.tuples(accel_field, accel_field, accel_field)),
        "orientation": draw(st.tuples(weird, weird, weird, weird)),
        "gyro_covariance": draw(covariance), "accel_covariance": draw(covariance),
        "orientation_covariance": draw(covariance),
        "frame_id": draw(st.one_of(st.just("imu_link"), text)),
        "corrupt": draw(st.one_of(st.none(), st.none(), st.none(), st.none(),
                                  st.integers(0, 400), st.binary(max_size=40))),
    }


def imu_bytes(spec: dict, clock_ns: int) -> bytes:
    """Serialize ``spec`` with rclpy (independent of ros_codec); corrupt it if asked."""
    msg = Imu()
    stamp = spec["override_ns"] if spec["override_ns"] is not None else clock_ns
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    msg.header.frame_id = spec["frame_id"]
    o = msg.orientation
    o.x, o.y, o.z, o.w = spec["orientation"]
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = spec["gyro"]
    a = msg.linear_acceleration
    a.x, a.y, a.z = spec["accel"]
    msg.angular_velocity_covariance = spec["gyro_covariance"]
    msg.linear_acceleration_covariance = spec["accel_covariance"]
    msg.orientation_covariance = spec["orientation_covariance"]
    buf = serialize_message(msg)
    corrupt = spec["corrupt"]
    if isinstance(corrupt, int):  # truncated: always shorter than the 37 doubles need
        return buf[: min(corrupt, len(buf) - 1)]
    if isinstance(corrupt, bytes):  # garbage that is not a CDR header
        return b"\x07" + corrupt
    return buf


def quaternions_of(buffers: list[bytes]) -> list[tuple[str, tuple[float, ...]]]:
    """(frame_id, (x, y, z, w)) of serialized QuaternionStamped, decoded by rclpy."""
    out = []
    for buf in buffers:
        m = deserialize_message(buf, QuaternionStamped)
        out.append((m.header.frame_id, (m.quaternion.x, m.quaternion.y, m.quaternion.z,
                                        m.quaternion.w)))
    return out


def is_finite_unit(q: tuple[float, ...]) -> bool:
    return all(math.isfinite(v) for v in q) and abs(math.sqrt(sum(v * v for v in q)) - 1) < 1e-6


class _Recorder:
    """Stands in for the node's attitude publisher: keeps the bytes, forwards them."""

    def __init__(self, publisher: object) -> None:
        self.publisher = publisher
        self.buffers: list[bytes] = []

    def publish(self, buf: bytes) -> None:
        self.buffers.append(buf)
        self.publisher.publish(buf)


_namespaces = iter(range(10**9))


@pytest.fixture(scope="module")
def estimator_node_factory(rclpy_context):
    made = []

    def factory(**kwargs):
        node = AttitudeEstimatorNode(namespace=f"/fuzz{next(_namespaces)}", **kwargs)
        made.append(node)
        return node

    yield factory
    for node in made:
        node.destroy_node()


def check_node_counts(node: object, sent: int) -> None:
    c = node.counts
    assert c["received"] == sent
    assert c["invalid_output"] == 0
    assert c["rejected"] == sum(c[r] for r in REASONS)
    assert c["received"] == c["published"] + c["rejected"], c
    for outcome, n in node.estimator.counts.items():
        assert c[outcome] == n


@pytest.mark.dds
@settings(max_examples=120, deadline=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(specs=st.lists(imu_spec(), max_size=40))
def test_node_message_path_fuzzed(estimator_node_factory, specs: list) -> None:
    """Garbage, truncations, every frame_id: no exception, every output valid, every message
    counted once under its reason; the first accepted message's frame_id locks the source
    (the others are other_source; source_timeout is long here)."""
    node = estimator_node_factory(parameter_overrides=[Parameter("source_timeout",
                                                                 value=3600.0)])
    recorder = _Recorder(node.attitude_publisher)
    node.attitude_publisher = recorder
    clock_ns = 1_000_000_000_000
    expected = {"malformed": 0, "no_gyro": 0, "other_source": 0}
    locked = None
    for spec in specs:
        clock_ns = max(1, clock_ns + round(spec["step"] * 1e9))
        buf = imu_bytes(spec, clock_ns)
        if spec["corrupt"] is not None:
            expected["malformed"] += 1
        elif locked is not None and spec["frame_id"] != locked:
            expected["other_source"] += 1
        elif spec["gyro_covariance"][0] == -1.0:
            expected["no_gyro"] += 1
        published = len(recorder.buffers)
        node.process_imu_bytes(buf)
        if locked is None and len(recorder.buffers) > published:
            locked = spec["frame_id"]
    check_node_counts(node, len(specs))
    assert {k: node.counts[k] for k in expected} == expected
    published = quaternions_of(recorder.buffers)
    assert len(published) == node.counts["published"]
    assert all(is_finite_unit(q) for _, q in published)
    node.attitude_publisher = recorder.publisher
    node.destroy_node()


# ---------------------------------------------------------------------------- over DDS
def _diagnostic_values(array_msg: object, name: str) -> dict[str, str] | None:
    for status in array_msg.status:
        if status.name == name:
            return {kv.key: kv.value for kv in status.values}
    return None


@pytest.fixture(scope="module")
def dds_rig(estimator_node_factory):
    """One estimator node (reliable deep input so counts are exact) + a peer, over DDS."""
    node = estimator_node_factory(parameter_overrides=[
        Parameter("qos_reliability", value="reliable"), Parameter("qos_depth", value=5000),
        Parameter("diagnostics_period", value=0.1), Parameter("source_timeout", value=3600.0)])
    peer = rclpy.create_node("fuzz_peer", namespace=node.get_namespace())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(peer)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    rig = {"node": node, "peer": peer, "executor": executor, "attitudes": [],
           "diagnostics": [], "sent": 0, "clock_ns": 2_000_000_000_000,
           "expected": {"non_finite": 0, "no_gyro": 0, "other_source": 0}, "locked": None}
    rig["publisher"] = peer.create_publisher(Imu, "imu/data_raw", qos)
    peer.create_subscription(QuaternionStamped, "attitude", rig["attitudes"].append, qos)
    peer.create_subscription(DiagnosticArray, "/diagnostics", rig["diagnostics"].append, 100)
    assert spin_until(executor, lambda: rig["publisher"].get_subscription_count() >= 1 and
                      node.attitude_publisher.get_subscription_count() >= 1, 15.0)
    yield rig
    executor.shutdown()
    peer.destroy_node()


dds_message = st.fixed_dictionaries({
    "fault": st.sampled_from(["none", "none", "none", "nan_gyro", "inf_accel", "no_gyro"]),
    "frame_id": st.sampled_from(["imu_link", "imu_link", "imu_other", "", "bödy ✈"]),
    "gyro_covariance": st.one_of(st.just([0.0] * 9), st.lists(
        st.sampled_from([math.nan, math.inf, -1.0, 0.01]), min_size=9, max_size=9).filter(
        lambda c: c[0] != -1.0)),
    "accel_covariance": covariance, "orientation_covariance": covariance,
})


@pytest.mark.dds
@settings(max_examples=6, deadline=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(messages=st.lists(dds_message, min_size=1, max_size=30))
def test_node_over_dds_fuzzed(dds_rig: dict, messages: list) -> None:
    """Several frame_ids (the first good message's locks the source: the others are
    other_source), non-finite covariances, −1 markers over DDS: outputs stay valid, every
    rejection shows up in /diagnostics under its reason."""
    rig = dds_rig
    node, executor = rig["node"], rig["executor"]
    sent_frames = {}
    for m in messages:
        rig["clock_ns"] += 5_000_000
        spec = {"step": 0.0, "override_ns": None, "gyro": (0.01, -0.02, 0.03),
                "accel": (0.0, 0.0, G), "orientation": (0.0, 0.0, 0.0, 1.0),
                "gyro_covariance": list(m["gyro_covariance"]),
                "accel_covariance": m["accel_covariance"],
                "orientation_covariance": m["orientation_covariance"],
                "frame_id": m["frame_id"], "corrupt": None}
        if rig["locked"] is not None and m["frame_id"] != rig["locked"]:
            rig["expected"]["other_source"] += 1  # another IMU's message: none of its faults
            if m["fault"] == "no_gyro":
                spec["gyro_covariance"][0] = -1.0
        elif m["fault"] == "nan_gyro":
            spec["gyro"] = (math.nan, 0.0, 0.0)
            rig["expected"]["non_finite"] += 1
        elif m["fault"] == "inf_accel":
            spec["accel"] = (0.0, -math.inf, G)
            rig["expected"]["non_finite"] += 1
        elif m["fault"] == "no_gyro":
            spec["gyro_covariance"][0] = -1.0
            rig["expected"]["no_gyro"] += 1
        else:
            sent_frames[rig["clock_ns"]] = m["frame_id"]
            rig["locked"] = rig["locked"] or m["frame_id"]  # a good message locks
        rig["publisher"].publish(imu_bytes(spec, rig["clock_ns"]))
        rig["sent"] += 1
        executor.spin_once(timeout_sec=0)
    assert spin_until(executor, lambda: node.counts["received"] >= rig["sent"], 15.0)
    assert spin_until(executor, lambda: len(rig["attitudes"]) >= node.counts["published"], 15.0)
    check_node_counts(node, rig["sent"])
    for msg in rig["attitudes"]:
        q = msg.quaternion
        assert is_finite_unit((q.x, q.y, q.z, q.w))
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp in sent_frames:
            assert msg.header.frame_id == sent_frames[stamp]
    name = "attitude_estimator: IMU input"

    def diagnostics_caught_up() -> bool:
        values = rig["diagnostics"] and _diagnostic_values(rig["diagnostics"][-1], name)
        return bool(values) and int(values["received"]) == rig["sent"]

    rig["diagnostics"].clear()
    assert spin_until(executor, diagnostics_caught_up, 10.0)
    values = _diagnostic_values(rig["diagnostics"][-1], name)
    for reason, n in rig["expected"].items():
        assert int(values[REASONS_KEY.format(reason)]) == n, (reason, values)
    assert int(values["published"]) == node.counts["published"]
    assert int(values["invalid output suppressed"]) == 0
