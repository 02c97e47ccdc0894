"""The floor of a burst of oversized messages: a bare rclpy process, no dmsmd_ros code (run by file path).

One raw subscription on the attacked topic (the agents' QoS: reliable, volatile, keep last ``depth``)
and a genuine publisher -> subscriber pair of small ``std_msgs/Float64MultiArray`` messages at ``hz``
in the same process (the publisher in a thread of its own, as the agents' neighbours are other
processes' writers: it needs the GIL only to call ``publish``). The executor's take of each sample is
timed where rclpy does it (``Executor._take_subscription``: ``rcl_take_serialized_message`` and the
copy into a Python ``bytes``), with the calling thread's CPU time and page faults. Each genuine message
carries its index; its delay is its arrival time minus the time it was due (``t0 + k / hz``), so a
publisher held up by the GIL counts as well as a subscriber held up by a take. Prints ``ready`` once
the genuine pair matched, then one JSON line when ``burst`` big samples arrived (or ``wait`` s passed
without one).

Usage: ``python burst_floor_process.py '<json config>'`` (keys: topic, genuine_topic, depth, hz,
burst, executor ``single`` | ``multi``, wait).
"""

from __future__ import annotations

import json
import resource
import sys
import threading
import time


def main(cfg: dict) -> dict:
    import rclpy
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    takes: list[dict] = []
    sizes: list[int] = []
    base = SingleThreadedExecutor if cfg["executor"] == "single" else MultiThreadedExecutor

    class TimedExecutor(base):  # type: ignore[misc, valid-type]
        def _take_subscription(self, sub):
            if sub is not big:
                return super()._take_subscription(sub)
            r0, c0, t0 = resource.getrusage(resource.RUSAGE_THREAD), time.thread_time(), time.perf_counter()
            out = super()._take_subscription(sub)
            t1, c1, r1 = time.perf_counter(), time.thread_time(), resource.getrusage(resource.RUSAGE_THREAD)
            takes.append({"at": t0, "wall_s": t1 - t0, "cpu_s": c1 - c0, "minflt": r1.ru_minflt - r0.ru_minflt,
                          "majflt": r1.ru_majflt - r0.ru_majflt})
            return out

    rclpy.init()
    node = rclpy.create_node("burst_floor")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=cfg["depth"], reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    groups = ([MutuallyExclusiveCallbackGroup(), MutuallyExclusiveCallbackGroup()] if cfg["executor"] == "multi"
              else [None, None])
    big = node.create_subscription(Float64MultiArray, cfg["topic"], lambda raw: sizes.append(len(raw)), qos,
                                   raw=True, callback_group=groups[0])
    arrivals: dict[int, float] = {}
    node.create_subscription(Float64MultiArray, cfg["genuine_topic"],
                             lambda m: arrivals.setdefault(int(m.data[0]), time.perf_counter()), qos,
                             callback_group=groups[1])
    pub = node.create_publisher(Float64MultiArray, cfg["genuine_topic"], qos)
    executor = TimedExecutor()
    executor.add_node(node)
    while pub.get_subscription_count() == 0:
        executor.spin_once(timeout_sec=0.05)
    stop = threading.Event()
    period = 1.0 / cfg["hz"]
    sent: dict[int, tuple[float, float]] = {}
    t0 = time.perf_counter()

    def publish() -> None:
        k = 0
        while not stop.is_set():
            due = t0 + k * period
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            msg = Float64MultiArray()
            msg.data = [float(k)] + [0.0] * 20
            pub.publish(msg)
            sent[k] = (due, time.perf_counter())
            k += 1

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    print("ready", flush=True)
    last = time.perf_counter()
    while len(sizes) < cfg["burst"] and time.perf_counter() - last < cfg["wait"]:
        n = len(sizes)
        executor.spin_once(timeout_sec=0.05)
        if len(sizes) > n:
            last = time.perf_counter()
    end = time.perf_counter() + 2.0
    while time.perf_counter() < end:
        executor.spin_once(timeout_sec=0.05)
    stop.set()
    thread.join()
    rss_peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    rclpy.try_shutdown()

    def window(ks):
        delays = [arrivals.get(k, float("inf")) - sent[k][0] for k in ks if k in sent]
        late_pub = [sent[k][1] - sent[k][0] for k in ks if k in sent]
        return {"messages": len(delays), "lost": sum(d == float("inf") for d in delays),
                "largest_delay_s": max((d for d in delays if d != float("inf")), default=None),
                "largest_publish_lateness_s": max(late_pub, default=None)}

    ks = sorted(sent)[:-5]  # the last few may still be in flight when the executor stopped
    if takes:  # "during": due from 1 s before the first big take to 1 s after the last one ended
        start, stop_at = takes[0]["at"] - 1.0, takes[-1]["at"] + takes[-1]["wall_s"] + 1.0
        during = [k for k in ks if start <= sent[k][0] <= stop_at]
        before = [k for k in ks if sent[k][0] < start]
    else:
        during, before = ks, []
    return {"sizes": sizes, "takes": takes, "genuine_during": window(during), "genuine_before": window(before),
            "rss_peak_mb": rss_peak_mb}


if __name__ == "__main__":
    print(json.dumps(main(json.loads(sys.argv[1]))), flush=True)
