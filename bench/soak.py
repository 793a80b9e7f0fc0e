"""Soak run: the node for N minutes at 1 kHz with ~3 % malformed input, then a recovery check.

``python bench/soak.py`` (10 min; ``--minutes M`` or ``--seconds S`` to change). Isolated like
``bench/benchmark.py`` (private network namespace, LOCALHOST discovery). Not a CI test:
``test/test_soak.py`` runs a 30 s version that asserts invariants only.

The node (``attitude_estimator`` console script, own process, default parameters) is fed by
``bench/imu_source.py --malformed F --gap-every S``: level data turning slowly about the
vertical, a fraction F of the messages replaced by NaN / ±Inf / ±1e30 in a gyro or accel
component, zero accel, or a stale stamp (equal or 1 µs … 50 ms back), plus a 0.15 s pause
(forward stamp gap > max_dt) every S s. Then 3 s of clean level data.

Reported:

* RSS growth: VmRSS (``/proc/PID/status``) at the end − VmRSS after the warm-up (first 20 %
  of the run, at most 60 s), and the maximum;
* CPU: node utime + stime over the run (% of one core, µs per message);
* loss: good messages sent whose stamp never came back on ``attitude``, %; the node's own
  ``/diagnostics`` counts (received, published) tell whether a loss happened at the node's
  best-effort input or between its reliable output (keep-last ``attitude_qos_depth``) and the
  collector;
* outputs from malformed input (a stamp not among the good ones, or one output twice), and
  invalid outputs (non-finite or non-unit quaternions): both must be 0. A malformed message
  with a zero or huge acceleration but a valid gyro is used for gyro propagation only (the
  core's ``gyro_only``): its output is counted apart (``outputs_from_degraded``) and must be
  valid like every other;
* recovery: from the start of the clean phase, time until the output stays within 1° of level,
  and the final tilt.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import time
from array import array
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmark import (
    BENCH,
    Collector,
    cpu_seconds,
    ensure_isolated,
    imu_source,
    machine,
    node_command,
    rss_bytes,
    start,
    stop,
)

INPUT_STATUS = "attitude_estimator: IMU input"


def _read_stamps(path: str) -> array:
    stamps = array("q")
    with open(path, "rb") as f:
        stamps.frombytes(f.read())
    os.unlink(path)
    return stamps


class _Diagnostics:
    """Latest ``/diagnostics`` IMU-input key/values whose hardware_id is ``frame_id``."""

    def __init__(self, node: object, frame_id: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.frame_id = frame_id
        self.values: dict[str, str] = {}
        self.subscription = node.create_subscription(
            DiagnosticArray, "/diagnostics", self._on_message, 10)

    def _on_message(self, msg: object) -> None:
        for status in msg.status:
            if status.name == INPUT_STATUS and status.hardware_id == self.frame_id:
                self.values = {kv.key: kv.value for kv in status.values}


def run_soak(ros_node: object, seconds: float, rate: float = 1000.0, malformed: float = 0.03,
             gap_every: float = 10.0, recovery_s: float = 3.0, namespace: str = "/soak",
             log: Path | None = None, progress: bool = True) -> dict:
    """Run the soak against a fresh node process; ``ros_node`` hosts the collector."""
    from rclpy.executors import SingleThreadedExecutor

    frame_id = f"soak_imu_{os.getpid()}"
    collector = Collector(ros_node, f"{namespace}/attitude", check_quaternion=True)
    diagnostics = _Diagnostics(ros_node, frame_id)
    executor = SingleThreadedExecutor()
    executor.add_node(ros_node)

    def collect(duration: float) -> None:
        end = time.monotonic() + duration
        while (left := end - time.monotonic()) > 0:
            collector.poll(min(left, 0.05))
            executor.spin_once(timeout_sec=0)

    cmd = node_command()
    if cmd is None:
        raise RuntimeError("the node (attitude_estimator) is not installed")
    node = start([*cmd, "--ros-args", "-r", f"__ns:={namespace}"], log)
    topic = ["--topic", f"{namespace}/imu/data_raw", "--frame-id", frame_id]
    with tempfile.NamedTemporaryFile(suffix=".stamps", delete=False) as tmp:
        soak_stamps = tmp.name
    with tempfile.NamedTemporaryFile(suffix=".stamps", delete=False) as tmp:
        clean_stamps = tmp.name
    with tempfile.NamedTemporaryFile(suffix=".stamps", delete=False) as tmp:
        degraded_stamps = tmp.name
    with tempfile.NamedTemporaryFile(suffix=".stamps", delete=False) as tmp:
        stale_pairs = tmp.name
    try:
        if not collector.wait_until(lambda: collector.publisher_count() > 0, 30.0):
            raise RuntimeError(f"node not discovered (see {log})")
        source = imu_source(rate, soak_stamps, extra=[
            *topic, "--duration", str(seconds), "--malformed", str(malformed),
            "--gap-every", str(gap_every), "--degraded-out", degraded_stamps,
            "--stale-out", stale_pairs])
        source.stdout.readline()  # "started"
        t0 = time.monotonic()
        cpu0 = cpu_seconds(node.pid)
        warmup = min(60.0, 0.2 * seconds)
        rss: list[tuple[float, int]] = [(0.0, rss_bytes(node.pid))]
        next_report = 60.0
        while source.poll() is None:
            collect(min(1.0, max(0.05, seconds + 1 - (time.monotonic() - t0))))
            elapsed = time.monotonic() - t0
            if node.poll() is not None:
                raise RuntimeError(f"node died (exit {node.returncode}), see {log}")
            rss.append((elapsed, rss_bytes(node.pid)))
            if progress and elapsed >= next_report:
                next_report += 60.0
                print(f"  {elapsed:5.0f} s: RSS {rss[-1][1] / 2**20:.1f} MiB, "
                      f"{len(collector.stamps)} outputs, {collector.invalid} invalid", flush=True)
        soak_seconds = time.monotonic() - t0
        cpu = cpu_seconds(node.pid) - cpu0
        summary = json.loads(source.stdout.read().strip().splitlines()[-1])
        collect(0.5)
        soak_outputs = len(collector.stamps)
        clean = imu_source(rate, clean_stamps, extra=[*topic, "--duration", str(recovery_s)])
        clean.stdout.readline()
        while clean.poll() is None:
            collect(0.1)
        collect(0.5)
        clean_summary = json.loads(clean.stdout.read().strip().splitlines()[-1])
        alive = node.poll() is None
        rss_end = rss_bytes(node.pid) if alive else 0
        collect(1.0)  # one more diagnostics period
    finally:
        code = stop(node)
        executor.remove_node(ros_node)
        ros_node.destroy_subscription(collector.subscription)
        ros_node.destroy_subscription(diagnostics.subscription)
    good = _read_stamps(soak_stamps)
    clean_sent = _read_stamps(clean_stamps)
    good_set = set(good)
    degraded = set(_read_stamps(degraded_stamps))
    seen = Counter(collector.stamps[:soak_outputs])
    delivered = sum(1 for s in good_set if s in seen)
    # a stale message is in sequence for the node if the good one it is stale against never
    # reached it (best effort loses some on a loaded host): its output is then no defect; it
    # is one if that good message has an output too
    pairs = _read_stamps(stale_pairs)
    unseen_stale = {s for s, ref in zip(pairs[::2], pairs[1::2], strict=True) if ref not in seen}
    from_unseen_stale = sum(n for s, n in seen.items() if s in unseen_stale)
    accounted = good_set | degraded | unseen_stale  # (once: not per output)
    from_malformed = sum(n for s, n in seen.items() if s not in accounted) + sum(
        n - 1 for n in seen.values() if n > 1)
    from_degraded = sum(n for s, n in seen.items() if s in degraded)
    # recovery: first clean-phase output from which on every output is within 1° of level
    clean_start = clean_sent[0] if clean_sent else 0
    phase = [(s, t) for s, t in zip(collector.stamps[soak_outputs:],
                                    collector.tilts[soak_outputs:], strict=True)
             if s >= clean_start]
    recovered_at = None
    for s, tilt in phase:
        if not tilt < 1.0:
            recovered_at = None
        elif recovered_at is None:
            recovered_at = s
    rss_warm = next((b for t, b in rss if t >= warmup), rss[-1][1])
    return {
        "seconds": soak_seconds, "rate_hz": rate, "malformed_fraction": malformed,
        "sent": summary["sent"], "good_sent": len(good), "malformed_sent": summary["malformed"],
        "gaps": summary["gaps"], "skipped_slots": summary["skipped"],
        "outputs": soak_outputs, "delivered_good": delivered,
        "loss_pct": 100.0 * (1 - delivered / max(len(good), 1)),
        "outputs_from_malformed": from_malformed, "outputs_from_degraded": from_degraded,
        "outputs_from_stale_after_a_lost_message": from_unseen_stale,
        "invalid_outputs": collector.invalid,
        "cpu_pct": 100.0 * cpu / soak_seconds, "cpu_us_per_msg": 1e6 * cpu / max(summary["sent"],
                                                                                  1),
        "rss_start_mib": rss[0][1] / 2**20, "rss_after_warmup_mib": rss_warm / 2**20,
        "rss_end_mib": rss_end / 2**20, "rss_max_mib": max(b for _, b in rss) / 2**20,
        "rss_growth_mib": (rss_end - rss_warm) / 2**20, "warmup_s": warmup,
        "recovery_outputs": len(phase),
        "recovery_s": None if recovered_at is None else (recovered_at - clean_start) * 1e-9,
        "final_tilt_deg": phase[-1][1] if phase else None,
        "recovery_first_tilts_deg": [t for _, t in phase[:5]],
        "alive": alive, "exit_code": code, "diagnostics": diagnostics.values,
        # where a loss happened: node input (DDS best effort) or node → collector
        "sent_total": summary["sent"] + clean_summary["sent"],
        "node_received": int(diagnostics.values.get("received", -1)),
        "node_published": int(diagnostics.values.get("published", -1)),
    }


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example (the script isolates DDS itself; a 60 s soak):\n"
               "  .venv/bin/python bench/soak.py --seconds 60\n")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, help="overrides --minutes")
    parser.add_argument("--rate", type=float, default=1000.0, help="Hz")
    parser.add_argument("--malformed", type=float, default=0.03, help="fraction of bad messages")
    parser.add_argument("--gap-every", type=float, default=10.0, help="s between 0.15 s pauses")
    parser.add_argument("--json", default=str(BENCH / "soak_results.json"))
    args = parser.parse_args(argv)
    isolation = ensure_isolated(str(Path(__file__).resolve()), argv)
    seconds = args.seconds if args.seconds is not None else 60.0 * args.minutes
    import rclpy

    rclpy.init()
    ros_node = rclpy.create_node("soak_collector")
    signal.signal(signal.SIGINT, signal.default_int_handler)
    log = Path(tempfile.gettempdir()) / "attitude_soak_node.log"
    print(f"soak: {seconds:.0f} s at {args.rate:g} Hz, {100 * args.malformed:g} % malformed "
          f"(node log {log})", flush=True)
    try:
        result = run_soak(ros_node, seconds, args.rate, args.malformed, args.gap_every, log=log)
    finally:
        ros_node.destroy_node()
        rclpy.try_shutdown()
    result.update(machine=machine(), isolation=isolation)
    for key, value in result.items():
        if key not in ("machine", "diagnostics"):
            print(f"  {key:24s} {value:.3f}" if isinstance(value, float) else
                  f"  {key:24s} {value}")
    print("  node diagnostics: " + ", ".join(
        f"{k}={v}" for k, v in result["diagnostics"].items()
        if k.startswith(("received", "used", "published", "rejected", "time", "re-init"))))
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")
    ok = (result["alive"] and result["invalid_outputs"] == 0
          and result["outputs_from_malformed"] == 0 and result["recovery_s"] is not None)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
