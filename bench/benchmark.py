"""Benchmark of the attitude estimator: ROS node vs a bare relay, the core, startup time.

Run ``python bench/benchmark.py`` (≈ 4 min) or ``--quick`` (< 1 min). DDS stays inside a
private network namespace: when not already isolated the script re-executes itself under
``unshare -n`` with loopback up and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (fallback when
``unshare`` is not permitted: LOCALHOST discovery plus a random ``ROS_DOMAIN_ID``).

Measured, per consumer process (``bench/relay.py`` and the node ``attitude_estimator``), fed
by ``bench/imu_source.py`` at each rate, over a steady window that excludes start-up:

* CPU per message, µs = Δ(utime + stime) of the consumer (``/proc/PID/stat``, all threads)
  / inputs sent in the window; also from ``/proc/PID/task/*/schedstat`` (ns resolution);
* delivered % = outputs whose stamp lies in the window / inputs stamped in the window;
* latency publisher → ``attitude``: ``time.time_ns()`` at receipt − header stamp (the
  publisher stamps with ``time.time_ns()`` at send, same machine), p50 and p99;
* start-up: consumer process start → first ``attitude`` message while input flows.

The collector is this process: a raw subscription drained from a bare wait set (no executor),
decoding only the stamp. Core: µs per ``AttitudeEstimator.update`` over a BROAD trial with the
EKF on and off, and offline evaluation throughput (``estimate_batch`` + metric) over the trials.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from array import array
from pathlib import Path

from attitude_estimator.data.ros_convention import stamp_to_nanoseconds

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
VENV_BIN = ROOT / ".venv" / "bin"
PYTHON = str(VENV_BIN / "python") if (VENV_BIN / "python").exists() else sys.executable
BROAD = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "broad"  # beside the repo
_ISOLATED = "ATTITUDE_ESTIMATOR_ISOLATION"  # same variable as scripts/isolated
_STAMP = struct.Struct("<iI")
_QUATERNION = struct.Struct("<4d")
CLK_TCK = os.sysconf("SC_CLK_TCK")


# --------------------------------------------------------------------------- isolation
def ensure_isolated(script: str, argv: list[str]) -> str:
    """Re-exec ``script`` in a private network namespace unless already isolated.

    Same rules as ``scripts/isolated``. Returns how DDS is isolated: ``"netns"`` or
    ``"domain <id>"`` (fallback).
    """
    if os.environ.get(_ISOLATED) and os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST":
        return os.environ[_ISOLATED]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    for name in ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS"):
        env.pop(name, None)
    if shutil.which("unshare") and subprocess.run(
        ["unshare", "-n", "true"], capture_output=True
    ).returncode == 0:
        env[_ISOLATED] = "netns"
        inner = 'ip link set lo up && exec "$@"'
        cmd = ["unshare", "-n", "sh", "-c", inner, "sh", sys.executable, script, *argv]
        os.execvpe("unshare", cmd, env)
    domain = random.randint(1, 101)
    env.update(ROS_DOMAIN_ID=str(domain), **{_ISOLATED: "domain"})
    os.environ.clear()
    os.environ.update(env)
    return f"domain {domain}"


# --------------------------------------------------------------------------- processes
def node_command() -> list[str] | None:
    """How to start the project's node: console script, else ``python -m``, else None."""
    script = VENV_BIN / "attitude_estimator"
    if script.exists():
        return [str(script)]
    if (ROOT / "attitude_estimator" / "ros" / "node.py").exists():
        return [PYTHON, "-m", "attitude_estimator.ros.run"]
    return None


CONSUMERS = {"relay": lambda: [PYTHON, str(BENCH / "relay.py")], "node": node_command}
NODE_ARGS: list[str] = []
"""Extra ``--ros-args`` for the node (``--node-args``), e.g. ``-p publish_imu:=false``."""
SOURCE_ARGS: list[str] = []
"""Extra options of every ``imu_source.py`` started (``--mag-rate``)."""
EXAMPLE = """\
examples (the script isolates DDS itself):
  .venv/bin/python bench/benchmark.py --quick --no-core              # 1 kHz and 4 kHz, < 1 min
  .venv/bin/python bench/benchmark.py --quick --no-core --mag-rate 100   # issue 12's check
"""


def start(cmd: list[str], log: Path | None = None) -> subprocess.Popen:
    """Start a process in ROOT with output to ``log`` (or discarded)."""
    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115 - owned by the child
    return subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, then SIGKILL after ``timeout``; returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def imu_source(rate: float, stamps_out: str | None = None, wait: int = 1,
               extra: list[str] | None = None) -> subprocess.Popen:
    """Start ``bench/imu_source.py`` (JSON lines on its stdout); ``extra``: more options."""
    cmd = [PYTHON, str(BENCH / "imu_source.py"), "--rate", str(rate), "--wait-subscribers",
           str(wait), *SOURCE_ARGS, *(extra or [])]
    if stamps_out:
        cmd += ["--stamps-out", stamps_out]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)


def cpu_seconds(pid: int) -> float:
    """utime + stime of the whole process (all threads), s, from ``/proc/PID/stat``."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def run_seconds(pid: int) -> float:
    """Sum over live threads of on-CPU time, s, from ``/proc/PID/task/*/schedstat``."""
    total = 0
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{task}/schedstat") as f:
                total += int(f.read().split()[0])
        except (FileNotFoundError, ProcessLookupError):
            pass
    return total * 1e-9


def rss_bytes(pid: int) -> int:
    """Resident set size (VmRSS) of ``pid``, bytes."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for {pid}")


# --------------------------------------------------------------------------- collector
class Collector:
    """Raw subscription to ``attitude`` drained from a bare wait set.

    Records for each message the header stamp and the receive time (both int ns,
    CLOCK_REALTIME); with ``check_quaternion`` also counts outputs whose quaternion is not
    finite or not unit (|‖q‖ − 1| > 1e-6), keeps the last quaternion (x, y, z, w) and records
    each output's tilt from level, degrees: 2·arccos(√(w² + z²)) (ENU world).
    """

    def __init__(self, node: object, topic: str = "attitude", check_quaternion: bool = False,
                 imu_topic: str | None = None):
        from geometry_msgs.msg import QuaternionStamped
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Imu

        qos = QoSProfile(depth=5000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.msg_type = QuaternionStamped
        self.subscription = node.create_subscription(
            QuaternionStamped, topic, lambda _: None, qos, raw=True)
        # imu/data too (a consumer of the node's second output, as a drone's EKF would be):
        # drained and counted only
        self.imu_subscription = None if imu_topic is None else node.create_subscription(
            Imu, imu_topic, lambda _: None, qos, raw=True)
        self.imu_received = 0
        self.wait_set = _rclpy.WaitSet(2 if imu_topic else 1, 0, 0, 0, 0, 0,
                                       node.context.handle)
        self.check_quaternion = check_quaternion
        self.stamps = array("q")
        self.received = array("q")
        self.invalid = 0
        self.tilts = array("d")
        self.last_quaternion: tuple[float, ...] | None = None

    def publisher_count(self) -> int:
        return self.subscription.get_publisher_count()

    def poll(self, timeout: float) -> int:
        """Wait up to ``timeout`` s for data, take everything available; returns the count."""
        ws = self.wait_set
        ws.clear_entities()
        ws.add_subscription(self.subscription.handle)
        if self.imu_subscription is not None:
            ws.add_subscription(self.imu_subscription.handle)
        ws.wait(int(timeout * 1e9))
        if self.imu_subscription is not None:
            take_imu, imu_type = (self.imu_subscription.handle.take_message,
                                  self.imu_subscription.msg_type)
            while take_imu(imu_type, True) is not None:
                self.imu_received += 1
        take = self.subscription.handle.take_message
        count = 0
        while True:
            taken = take(self.msg_type, True)
            if taken is None:
                return count
            now = time.time_ns()
            buf = taken[0]
            self.stamps.append(stamp_to_nanoseconds(*_STAMP.unpack_from(buf, 4)))
            self.received.append(now)
            if self.check_quaternion:
                self._check(buf)
            count += 1

    def _check(self, buf: bytes) -> None:
        (length,) = struct.unpack_from("<I", buf, 12)
        end = 16 + length
        q = _QUATERNION.unpack_from(buf, end + (-(end - 4) % 8))
        norm = math.sqrt(sum(v * v for v in q))
        if not all(math.isfinite(v) for v in q) or abs(norm - 1.0) > 1e-6:
            self.invalid += 1
            self.tilts.append(math.nan)
        else:
            _, _, z, w = q
            self.tilts.append(math.degrees(2.0 * math.acos(min(1.0, math.sqrt(w * w + z * z)))))
        self.last_quaternion = q

    def run_for(self, seconds: float) -> None:
        """Collect for ``seconds``."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.poll(min(left, 0.05))

    def wait_until(self, predicate, timeout: float) -> bool:
        """Collect until ``predicate()`` holds or ``timeout`` s pass."""
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self.poll(0.02)
        return True


# --------------------------------------------------------------------------- DDS points
def _percentile(values: list[float], p: float) -> float:
    if not values:
        return float("nan")
    values = sorted(values)
    return values[min(len(values) - 1, round(p / 100 * (len(values) - 1)))]


def measure_rate(collector: Collector, consumer: subprocess.Popen, rate: float,
                 warmup: float, window: float) -> dict:
    """Feed ``consumer`` at ``rate`` Hz (0 = max); measure over a steady ``window`` s."""
    with tempfile.NamedTemporaryFile(suffix=".stamps", delete=False) as tmp:
        stamps_file = tmp.name
    first = len(collector.stamps)
    source = imu_source(rate, stamps_file)
    try:
        if not collector.wait_until(lambda: len(collector.stamps) > first, 20.0):
            raise RuntimeError(f"no output at {rate} Hz")
        collector.run_for(warmup)
        t_a, cpu_a, run_a = time.time_ns(), cpu_seconds(consumer.pid), run_seconds(consumer.pid)
        pub_a, imu_a = cpu_seconds(source.pid), collector.imu_received
        collector.run_for(window)
        t_b, cpu_b, run_b = time.time_ns(), cpu_seconds(consumer.pid), run_seconds(consumer.pid)
        pub_b, imu_b = cpu_seconds(source.pid), collector.imu_received
        collector.run_for(0.3)
    finally:
        source.send_signal(signal.SIGINT)
    while source.poll() is None:
        collector.poll(0.05)
    collector.run_for(0.5)
    summary = json.loads(source.stdout.read().strip().splitlines()[-1])
    sent = array("q")
    with open(stamps_file, "rb") as f:
        sent.frombytes(f.read())
    os.unlink(stamps_file)
    inputs = sum(1 for s in sent if t_a <= s < t_b)
    got = [(r - s) * 1e-3 for s, r in zip(collector.stamps[first:], collector.received[first:],
                                              strict=True)
           if t_a <= s < t_b]
    seconds = (t_b - t_a) * 1e-9
    return {
        "rate_hz": rate, "input_hz": inputs / seconds, "output_hz": len(got) / seconds,
        "inputs": inputs, "outputs": len(got), "delivered_pct": 100.0 * len(got) / max(inputs, 1),
        "cpu_us_per_msg": 1e6 * (cpu_b - cpu_a) / max(inputs, 1),
        "cpu_us_per_output": 1e6 * (cpu_b - cpu_a) / max(len(got), 1),
        "cpu_sched_us_per_msg": 1e6 * (run_b - run_a) / max(inputs, 1),
        "cpu_pct": 100.0 * (cpu_b - cpu_a) / seconds,
        "publisher_cpu_pct": 100.0 * (pub_b - pub_a) / seconds,
        "latency_p50_us": _percentile(got, 50), "latency_p99_us": _percentile(got, 99),
        "source_rate_hz": summary["rate"], "imu_data_hz": (imu_b - imu_a) / seconds,
    }


def measure_startup(collector: Collector, cmd: list[str], log: Path) -> tuple[float,
                                                                             subprocess.Popen]:
    """Seconds from starting ``cmd`` to its first ``attitude`` output, input flowing at 1 kHz.

    Returns the time and the (still running) consumer process.
    """
    source = imu_source(1000.0, wait=0)
    source.stdout.readline()  # "started"
    first = len(collector.stamps)
    t0 = time.time_ns()
    consumer = start(cmd, log)
    try:
        if not collector.wait_until(lambda: len(collector.stamps) > first, 30.0):
            raise RuntimeError(f"{cmd}: no output within 30 s (see {log})")
        return (collector.received[first] - t0) * 1e-9, consumer
    except BaseException:
        stop(consumer)
        raise
    finally:
        stop(source)
        source.stdout.read()
        collector.run_for(0.3)


def bench_consumer(collector: Collector, name: str, cmd: list[str], rates: list[float],
                   warmup: float, window: float, startups: int, log: Path) -> dict:
    """Start-up time (``startups`` repeats, median) then every rate point on one process."""
    times = []
    consumer = None
    for i in range(startups):
        seconds, consumer = measure_startup(collector, cmd, log)
        times.append(seconds)
        if i < startups - 1:
            stop(consumer)
    assert consumer is not None
    try:
        cpu_a, t_a = cpu_seconds(consumer.pid), time.monotonic()
        collector.run_for(window / 2)
        idle_pct = 100.0 * (cpu_seconds(consumer.pid) - cpu_a) / (time.monotonic() - t_a)
        points = []
        for rate in rates:
            point = measure_rate(collector, consumer, rate, warmup, window)
            points.append(point)
            print(f"  {name:5s} {rate_label(rate):>5s}: {point['cpu_us_per_msg']:7.1f} µs/msg "
                  f"{point['delivered_pct']:6.2f} % p50 {point['latency_p50_us']:8.0f} µs",
                  flush=True)
        if consumer.poll() is not None:
            raise RuntimeError(f"{name} died (exit {consumer.returncode}), see {log}")
    finally:
        code = stop(consumer)
    return {"command": cmd, "startup_s": sorted(times)[len(times) // 2], "startup_all_s": times,
            "idle_cpu_pct": idle_pct, "exit_code": code, "points": points}


def rate_label(rate: float) -> str:
    return "max" if rate == 0 else f"{rate / 1000:g}k" if rate >= 1000 else f"{rate:g}"


# --------------------------------------------------------------------------- core
def bench_core(trials: int, repeats: int) -> dict:
    """µs per ``update`` (EKF on/off) on the first trial; offline samples/s on ``trials``."""
    sys.path.insert(0, str(ROOT))
    from tune_core import per_sample_us  # bench/ is on sys.path: the one core-timing loop

    from attitude_estimator.core.batch import estimate_batch
    from attitude_estimator.core.parameters import EstimatorParameters
    from attitude_estimator.data.broad import load_broad
    from attitude_estimator.evaluation.metrics import evaluate_trial

    files = sorted(BROAD.glob("*.hdf5"))[:trials]
    recordings = [load_broad(f) for f in files]
    rec = recordings[0]
    result: dict = {"trial": rec.name, "samples": len(rec)}
    for use_ekf in (True, False):
        params = EstimatorParameters().replace(use_ekf=use_ekf)
        result[f"update_us_ekf_{'on' if use_ekf else 'off'}"] = per_sample_us(
            rec.stamps, rec.gyro, rec.accel, params, repeats)
    params = EstimatorParameters()
    t = time.perf_counter()
    errors = []
    for r in recordings:
        res = estimate_batch(r.stamps, r.gyro, r.accel, params)
        errors.append(evaluate_trial(res.quaternions, r).inclination_rmse_deg)
    seconds = time.perf_counter() - t
    total = sum(len(r) for r in recordings)
    result.update(offline_trials=len(recordings), offline_samples=total,
                  offline_samples_per_s=total / seconds,
                  offline_mean_inclination_rmse_deg=sum(errors) / len(errors))
    return result


# --------------------------------------------------------------------------- report
def machine() -> dict:
    with open("/proc/cpuinfo") as f:
        model = next((line.split(":", 1)[1].strip() for line in f
                      if line.startswith("model name")), platform.processor())
    try:
        from importlib.metadata import version
        rclpy_version = version("ros-jazzy-rclpy")
    except Exception:  # any packaging layout
        rclpy_version = "?"
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "rclpy": rclpy_version, "rmw": os.environ.get("RMW_IMPLEMENTATION",
                                                          "rmw_fastrtps_cpp (default)"),
            "kernel": platform.release(), "load_avg_1min": os.getloadavg()[0]}


def table(results: dict) -> str:
    m = results["machine"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, rclpy "
             f"{m['rclpy']}, {m['rmw']}, load {m['load_avg_1min']:.2f}, DDS {results['isolation']}",
             f"node arguments: {results.get('node_args') or 'none'}; imu/data subscribed: "
             f"{results.get('imu_subscriber', False)}; magnetometer: "
             + (f"{results['mag_rate_hz']:g} Hz on imu/mag (the node takes it, the relay does "
                "not; µs/input are per IMU message)" if results.get("mag_rate_hz") else "none"),
             "", "| consumer | rate | in Hz | out Hz | imu/data Hz | CPU µs/input | "
             "(schedstat) | CPU µs/output | CPU % | delivered % | p50 µs | p99 µs |",
             "|---" * 12 + "|"]
    dds = results["dds"]
    for name, res in dds.items():
        for p in res["points"]:
            lines.append(
                f"| {name} | {rate_label(p['rate_hz'])} | {p['input_hz']:.0f} | "
                f"{p['output_hz']:.0f} | {p.get('imu_data_hz', 0):.0f} | "
                f"{p['cpu_us_per_msg']:.1f} | "
                f"{p['cpu_sched_us_per_msg']:.1f} | {p['cpu_us_per_output']:.1f} | "
                f"{p['cpu_pct']:.0f} | "
                f"{p['delivered_pct']:.2f} | "
                f"{p['latency_p50_us']:.0f} | {p['latency_p99_us']:.0f} |")
    if "node" in dds and "relay" in dds:
        lines += ["", "| rate | node/relay CPU per input | (schedstat) | per output | "
                  "node/relay p50 latency |", "|---|---|---|---|---|"]
        for pn, pr in zip(dds["node"]["points"], dds["relay"]["points"], strict=True):
            lines.append(f"| {rate_label(pn['rate_hz'])} | "
                         f"{pn['cpu_us_per_msg'] / pr['cpu_us_per_msg']:.2f} | "
                         f"{pn['cpu_sched_us_per_msg'] / pr['cpu_sched_us_per_msg']:.2f} | "
                         f"{pn['cpu_us_per_output'] / pr['cpu_us_per_output']:.2f} | "
                         f"{pn['latency_p50_us'] / pr['latency_p50_us']:.2f} |")
    lines += ["", "| consumer | start-up to first output, s (median) | idle CPU % |",
              "|---|---|---|"]
    lines += [f"| {name} | {res['startup_s']:.2f} | {res['idle_cpu_pct']:.1f} |"
              for name, res in dds.items()]
    core = results.get("core")
    if core:
        lines += ["", f"core ({core['trial']}, {core['samples']} samples): "
                  f"{core['update_us_ekf_on']:.1f} µs/sample EKF on, "
                  f"{core['update_us_ekf_off']:.1f} µs/sample EKF off; offline "
                  f"{core['offline_samples_per_s']:.0f} samples/s over {core['offline_trials']} "
                  "trials (mean inclination RMSE "
                  f"{core['offline_mean_inclination_rmse_deg']:.2f}°)"]
    lines += [""] + [f"{'PASS' if ok else 'FAIL'}: {text}" for text, ok in results["checks"]]
    return "\n".join(lines)


def checks(results: dict) -> list[tuple[str, bool]]:
    """The targets of issues 6 and 12 (with ``--mag-rate``), each with whether it holds in
    this run."""
    out = []
    dds = results["dds"]
    if "node" in dds and "relay" in dds:
        for pn, pr in zip(dds["node"]["points"], dds["relay"]["points"], strict=True):
            if pn["rate_hz"] in (1000.0, 4000.0):
                for per in ("msg", "output"):
                    ratio = pn[f"cpu_us_per_{per}"] / pr[f"cpu_us_per_{per}"]
                    out.append((f"node CPU per {'input' if per == 'msg' else per} {ratio:.2f} × "
                                f"relay at {rate_label(pn['rate_hz'])} (≤ 0.5)", ratio <= 0.5))
            if pn["rate_hz"] == 1000.0:
                out.append((f"node delivers {pn['delivered_pct']:.2f} % at 1k (≥ 99 %)",
                            pn["delivered_pct"] >= 99.0))
            mag = results.get("mag_rate_hz", 0.0)
            if pn["rate_hz"] == 1000.0 and mag:  # issue 12
                ratio = pn["cpu_us_per_msg"] / pr["cpu_us_per_msg"]
                out.append((f"node CPU per IMU message with a {mag:g} Hz magnetometer "
                            f"{ratio:.2f} × the IMU-only relay at 1k (≤ 0.5)", ratio <= 0.5))
    core = results.get("core")
    if core:
        out.append((f"core {core['update_us_ekf_on']:.1f} µs/sample EKF on (≤ 15)",
                    core["update_us_ekf_on"] <= 15.0))
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=EXAMPLE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="< 1 min version")
    parser.add_argument("--json", default=str(BENCH / "results.json"), help="output file")
    parser.add_argument("--trials", type=int, default=12, help="BROAD trials for offline eval")
    parser.add_argument("--consumers", default="relay,node", help="comma list: relay,node")
    parser.add_argument("--no-core", action="store_true", help="skip the core benchmark")
    parser.add_argument("--no-dds", action="store_true", help="skip the DDS benchmark")
    parser.add_argument("--node-args", default="", help="ROS arguments for the node, e.g. "
                        "'-p publish_imu:=false' (default: none; imu/data is on)")
    parser.add_argument("--mag-rate", type=float, default=0.0, help="Hz: the source also "
                        "publishes sensor_msgs/MagneticField on imu/mag (the node takes it, "
                        "the relay does not) and a PASS/FAIL line checks issue 12's target "
                        "at 1 kHz; default 0 = none")
    parser.add_argument("--no-imu-subscriber", action="store_true",
                        help="do not subscribe to imu/data (the node's second output)")
    parser.add_argument("--node-command", default="", help="command that starts the node "
                        "instead of the console script, e.g. another checkout's "
                        "'env PYTHONPATH=/tmp/old python -P -m attitude_estimator.ros.run' "
                        "(-P: else the repository's own package, in the working directory, "
                        "shadows PYTHONPATH)")
    args = parser.parse_args(argv)
    isolation = ensure_isolated(str(Path(__file__).resolve()), argv)
    if args.mag_rate > 0:
        SOURCE_ARGS[:] = ["--mag-rate", str(args.mag_rate)]
    rates = [1000.0, 4000.0] if args.quick else [200.0, 1000.0, 4000.0, 0.0]
    warmup, window, startups = (1.0, 2.5, 1) if args.quick else (1.5, 6.0, 3)
    results: dict = {"machine": machine(), "isolation": isolation, "quick": args.quick,
                     "window_s": window, "mag_rate_hz": args.mag_rate, "dds": {}}
    log = Path(tempfile.gettempdir()) / "attitude_bench_consumers.log"
    if not args.no_dds:
        import rclpy

        rclpy.init()
        node = rclpy.create_node("bench_collector")
        collector = Collector(node, imu_topic=None if args.no_imu_subscriber else "imu/data")
        results["node_args"] = args.node_args
        results["imu_subscriber"] = not args.no_imu_subscriber
        for name in args.consumers.split(","):
            cmd = CONSUMERS[name]()
            if name == "node" and args.node_command:
                cmd = args.node_command.split()
            if name == "node" and cmd and args.node_args:
                cmd = [*cmd, "--ros-args", *args.node_args.split()]
            if cmd is None:
                print(f"{name}: not available yet, skipped", flush=True)
                continue
            print(f"{name}: {' '.join(cmd)}", flush=True)
            results["dds"][name] = bench_consumer(collector, name, cmd, rates, warmup, window,
                                                  startups, log)
        node.destroy_node()
        rclpy.try_shutdown()
    if not args.no_core:
        try:
            results["core"] = bench_core(min(args.trials, 2) if args.quick else args.trials,
                                         1 if args.quick else 3)
        except ImportError as error:
            print(f"core benchmark skipped: {error}", flush=True)
    results["checks"] = checks(results)
    print(table(results))
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
