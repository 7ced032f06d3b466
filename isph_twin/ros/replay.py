"""Publish a bag over ROS 2 with its recorded spacing (``isph-twin replay``).

The messages go out as recorded (their CDR bytes, after a check that they decode), each at
``wall_start + (t - t_start) / rate``, with the QoS the bag recorded (reliability, durability,
depth). With ``clock`` a ``/clock`` (rosgraph_msgs/Clock) carries the bag time: at ``clock`` Hz
and right before every message, with that message's log time, so a node with
``use_sim_time`` sees its clock at the message's time when the message arrives.

Only rclpy publishers, no executor: nothing here needs spinning. Ctrl-C (or SIGTERM, which
rclpy turns into a shutdown) stops at once; the node is destroyed and rclpy shut down.
"""

import time

from isph_twin.io.bagio import Bag
from isph_twin.io.bagio import BagError
from isph_twin.io.bagio import FORCING_TYPES
from isph_twin.io.bagio import full_topic

NODE_NAME = 'isph_twin_replay'
DEFAULT_CLOCK_HZ = 40.0
_SLICE_NS = 20_000_000          # longest single sleep: keeps Ctrl-C and /clock ticks prompt


class ReplayError(Exception):
    """Bad replay request (options, topics, remapping)."""


def parse_remap(items):
    """``['FROM:=TO', ...]`` -> {full FROM: full TO}; ReplayError on a malformed item."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name
    out = {}
    for item in items or []:
        src, sep, dst = item.partition(':=')
        if not sep or not src.strip() or not dst.strip():
            raise ReplayError(f'--remap expects FROM:=TO, got {item!r}')
        src, dst = full_topic(src.strip()), full_topic(dst.strip())
        for name in (src, dst):
            try:
                validate_full_topic_name(name)
            except InvalidTopicNameException as e:
                raise ReplayError(f'--remap {item}: invalid topic name {name!r} ({e})') from None
        out[src] = dst
    return out


def qos_from_recorded(profiles):
    """An rclpy QoSProfile offering what the recorded publishers offered (reliability,
    durability, depth; version-9 names or version-8 integers); rclpy's default if none."""
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    depth = 10
    if not profiles:
        return QoSProfile(depth=depth)
    p = profiles[0]
    rel = {'reliable': ReliabilityPolicy.RELIABLE, 1: ReliabilityPolicy.RELIABLE,
           'best_effort': ReliabilityPolicy.BEST_EFFORT, 2: ReliabilityPolicy.BEST_EFFORT}
    dur = {'volatile': DurabilityPolicy.VOLATILE, 2: DurabilityPolicy.VOLATILE,
           'transient_local': DurabilityPolicy.TRANSIENT_LOCAL,
           1: DurabilityPolicy.TRANSIENT_LOCAL}
    depths = [q.get('depth') for q in profiles if isinstance(q.get('depth'), int)]
    if depths and max(depths) > 0:
        depth = max(depths)
    return QoSProfile(depth=depth,
                      reliability=rel.get(p.get('reliability'), ReliabilityPolicy.RELIABLE),
                      durability=dur.get(p.get('durability'), DurabilityPolicy.VOLATILE))


class Plan:
    """What a replay will publish: topics (bag name -> output name, type, QoS), time window."""

    def __init__(self, bag, rate=1.0, start=0.0, duration=None, topics=None, remap=None,
                 warn=print):
        from isph_twin.io.ros_conv import message_class
        if not rate > 0:
            raise ReplayError(f'--rate must be > 0, got {rate}')
        if start < 0:
            raise ReplayError(f'--start must be >= 0, got {start}')
        if duration is not None and not duration > 0:
            raise ReplayError(f'--duration must be > 0, got {duration}')
        self.rate = float(rate)
        remap = dict(remap or {})
        names = set(bag.topics)
        wanted = [full_topic(t) for t in topics] if topics else sorted(names)
        for t in wanted:
            if t not in names:
                warn(f'warning: topic {t} is not in {bag.path} (it has: '
                     f'{", ".join(sorted(names)) or "none"})')
        for t in remap:
            if t not in names:
                warn(f'warning: --remap {t}: no such topic in {bag.path}')
        self.outputs = {}       # bag topic -> (output topic, type, class, qos)
        taken = {}
        for t in wanted:
            info = bag.topics.get(t)
            if info is None or info.count == 0:
                continue
            out = remap.get(t, t)
            expected = FORCING_TYPES.get(out)
            if expected and info.type != expected:
                warn(f'warning: {bag.path}: topic {t} has type {info.type}, but {out} must be '
                     f'{expected}; not replayed')
                continue
            try:
                cls = message_class(info.type)
            except LookupError as e:
                warn(f'warning: {bag.path}: topic {t} not replayed: {e}')
                continue
            if out in taken and taken[out] != info.type:
                raise ReplayError(f'{out} would carry both {taken[out]} and {info.type}')
            taken[out] = info.type
            self.outputs[t] = (out, info.type, cls, qos_from_recorded(info.qos))
        if not self.outputs:
            raise ReplayError(f'{bag.path}: nothing to replay')
        self.t_start = bag.start_ns + int(round(start * 1e9))
        if self.t_start > bag.end_ns:
            raise ReplayError(f'--start {start:g} s is past the end of the bag '
                              f'({bag.duration_ns * 1e-9:g} s)')
        self.t_stop = (bag.end_ns + 1 if duration is None
                       else min(bag.end_ns + 1, self.t_start + int(round(duration * 1e9))))
        self.count = sum(bag.topics[t].count for t in self.outputs)
        self.span_s = (self.t_stop - 1 - self.t_start) * 1e-9


class Player:
    """Publish the messages of ``plan`` from ``bag`` on ``node``'s publishers."""

    def __init__(self, node, bag, plan, clock_hz=None, log=print):
        from rclpy.qos import QoSProfile
        from rclpy.qos import ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        self.node, self.bag, self.plan, self.log = node, bag, plan, log
        self.publishers = {t: node.create_publisher(cls, out, qos)
                           for t, (out, _, cls, qos) in plan.outputs.items()}
        self.clock_pub = None
        self.clock_period = 0
        if clock_hz is not None:
            if not clock_hz > 0:
                raise ReplayError(f'--clock must be > 0 Hz, got {clock_hz}')
            self.clock_pub = node.create_publisher(
                Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
            self.clock_period = int(1e9 / clock_hz)
            self._clock_msg = Clock()
        self.published = 0
        self.last_clock = None

    def running(self):
        """Is rclpy's context still up (no shutdown, e.g. by Ctrl-C)?"""
        import rclpy
        return rclpy.ok(context=self.node.context)

    def _publish_clock(self, t_ns):
        if self.last_clock is not None and t_ns < self.last_clock:
            t_ns = self.last_clock              # never backwards within one pass
        self.last_clock = t_ns
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(int(t_ns), 10**9)
        self.clock_pub.publish(self._clock_msg)

    def wait_for_subscribers(self, timeout):
        """Wait until each publisher has a subscriber, at most ``timeout`` s; False if not."""
        deadline = time.monotonic() + timeout
        while self.running():
            missing = [self.plan.outputs[t][0] for t, p in self.publishers.items()
                       if p.get_subscription_count() == 0]
            if not missing:
                return True
            if time.monotonic() >= deadline:
                self.log(f'warning: no subscriber on {", ".join(missing)} after {timeout:g} s; '
                         f'replaying anyway')
                return False
            time.sleep(0.02)
        return False

    def _wait(self, target_ns, wall0, t0):
        """Sleep until monotonic ``target_ns``, ticking /clock; False if rclpy shut down."""
        rate = self.plan.rate
        while True:
            if not self.running():
                return False
            now = time.monotonic_ns()
            if self.clock_pub is not None and now >= self._next_tick:
                self._publish_clock(t0 + int((now - wall0) * rate))
                self._next_tick = now + self.clock_period
            rem = target_ns - now
            if rem <= 0:
                return True
            step = min(rem, _SLICE_NS)
            if self.clock_pub is not None:
                step = min(step, max(self._next_tick - now, 0))
            if step > 0:
                time.sleep(step * 1e-9)

    def play_once(self, delay=0.0):
        """One pass over the window; returns False if stopped by a shutdown."""
        plan = self.plan
        t0 = plan.t_start
        if delay > 0:
            deadline = time.monotonic_ns() + int(delay * 1e9)
            while time.monotonic_ns() < deadline:
                if not self.running():
                    return False
                time.sleep(min(0.02, max(0.0, (deadline - time.monotonic_ns()) * 1e-9)))
        self.last_clock = None
        wall0 = time.monotonic_ns()
        self._next_tick = wall0
        for m in self.bag.messages(topics=list(plan.outputs), start_ns=t0, end_ns=plan.t_stop,
                                   deserialize=True):
            target = wall0 + int((m.t_ns - t0) / plan.rate)
            if not self._wait(target, wall0, t0):
                return False
            if self.clock_pub is not None:
                self._publish_clock(m.t_ns)
            self.publishers[m.topic].publish(m.data)
            self.published += 1
        return True

    def linger(self, timeout=1.0):
        """Give reliable subscribers up to ``timeout`` s to acknowledge the last messages."""
        from rclpy.duration import Duration
        from rclpy.qos import ReliabilityPolicy
        for t, p in self.publishers.items():
            reliable = self.plan.outputs[t][3].reliability == ReliabilityPolicy.RELIABLE
            if reliable and self.running():
                p.wait_for_all_acked(Duration(nanoseconds=int(timeout * 1e9)))


def replay(path, rate=1.0, start=0.0, duration=None, loop=False, clock=None, topics=None,
           remap=None, wait_subscribers=None, delay=0.0, log=print):
    """Replay the bag at ``path`` (see the module docstring); returns (published, stopped).

    BagError or ReplayError for a bag or request that cannot be replayed (before any DDS
    traffic). ``clock``: /clock rate [Hz] or None for no clock.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    with Bag(path, warn=log) as bag:
        plan = Plan(bag, rate=rate, start=start, duration=duration, topics=topics,
                    remap=parse_remap(remap), warn=log)
        topics_txt = ', '.join(out if out == t else f'{t} -> {out}'
                               for t, (out, *_) in plan.outputs.items())
        t_a = (plan.t_start - bag.start_ns) * 1e-9
        log(f'replaying {bag.path}: {topics_txt} ({plan.count} messages in the bag), bag time '
            f'{t_a:.6g}-{t_a + plan.span_s:.6g} s of {bag.duration_ns * 1e-9:.6g} s at rate '
            f'{rate:g}{", looping" if loop else ""}{", publishing /clock" if clock else ""}')
        rclpy.init(args=['isph-twin-replay'])     # not sys.argv: rcl would apply --remap
        node = None
        stopped = False
        player = None
        try:
            node = rclpy.create_node(NODE_NAME)
            player = Player(node, bag, plan, clock_hz=clock, log=log)
            if wait_subscribers is not None:
                player.wait_for_subscribers(wait_subscribers)
            while True:
                if not player.play_once(delay):
                    stopped = True
                    break
                if not loop:
                    player.linger()
                    break
        except (KeyboardInterrupt, ExternalShutdownException):
            stopped = True
        except Exception:
            # a shutdown (rclpy's Ctrl-C handler) that comes between the loop's check and a
            # publish makes rcl refuse that publish ("publisher's context is invalid"): a
            # stop, not a failure; anything raised while the context is still valid is one
            if player is None or player.running():
                raise
            stopped = True
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        published = player.published if player is not None else 0
        log(f'published {published} messages' + (' (stopped)' if stopped else ''))
        return published, stopped


__all__ = ['BagError', 'Plan', 'Player', 'ReplayError', 'parse_remap', 'qos_from_recorded',
           'replay']
