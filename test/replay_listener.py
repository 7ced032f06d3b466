"""Subscriber for test_replay.py: records when each message arrives, in its own process.

Usage: replay_listener.py OUT.json TOPIC COUNT TIMEOUT [--sim-time] [--absent TOPIC]

Subscribes TOPIC (geometry_msgs/PointStamped, reliable) and, with --absent, a TwistStamped
topic that should stay silent; prints ``ready`` once subscribed, then spins until COUNT
messages came or TIMEOUT seconds passed. Writes per message [monotonic receive time ns,
header stamp ns, node clock ns] (the node clock follows /clock with --sim-time), the number
of messages on the --absent topic and of /clock messages. Exit code 0 if COUNT arrived, 3 if not.
"""

import json
import sys
import time

from geometry_msgs.msg import PointStamped
from geometry_msgs.msg import TwistStamped
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock


def main(argv):
    out, topic, count, timeout = argv[1], argv[2], int(argv[3]), float(argv[4])
    sim = '--sim-time' in argv
    absent = argv[argv.index('--absent') + 1] if '--absent' in argv else None
    rclpy.init(args=['replay_listener'])
    overrides = [Parameter('use_sim_time', value=True)] if sim else []
    node = rclpy.create_node('replay_listener', parameter_overrides=overrides)
    got, other, clocks = [], [0], [0]

    def on_msg(msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        got.append([time.monotonic_ns(), stamp, node.get_clock().now().nanoseconds])

    def on_other(msg):
        other[0] += 1

    def on_clock(msg):
        clocks[0] += 1

    node.create_subscription(PointStamped, topic, on_msg, QoSProfile(depth=1000))
    if absent:
        node.create_subscription(TwistStamped, absent, on_other, QoSProfile(depth=1000))
    node.create_subscription(Clock, '/clock', on_clock,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    print('ready', flush=True)
    deadline = time.monotonic() + timeout
    try:
        while len(got) < count and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.02)
        linger = time.monotonic() + 0.2       # late stragglers on the --absent topic
        while time.monotonic() < min(linger, deadline):
            rclpy.spin_once(node, timeout_sec=0.02)
    finally:
        with open(out, 'w', encoding='utf-8') as f:
            json.dump({'received': got, 'absent': other[0], 'clock': clocks[0]}, f)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0 if len(got) >= count else 3


if __name__ == '__main__':
    sys.exit(main(sys.argv))
