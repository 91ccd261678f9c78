"""Replaying a recording into the graph, with simulated time (what ``ros2 bag play --clock`` does).

Each recorded message is republished unchanged (its CDR bytes: header stamps are the original
ones) at its log time, scaled by ``rate``, on a publisher with the QoS its recorded publishers
offered: reliable or best effort as they were, transient_local for latched topics (deep enough to
hold every recorded sample, since one player publisher stands for several latched ones: four
beacon nodes give four beacon-map samples). ``/clock`` (rosgraph_msgs/Clock) carries the
recording's time line, so that nodes started with ``use_sim_time`` see the stamps as current:
it is published at ``clock_hz`` and before each message, never behind the message about to go out,
and it stands still while the player is behind.

Before the first message the player publishes only ``/clock``, at the start of the time line:
with ``wait_for_subscribers_s`` until every played topic and ``/clock`` has a matched subscriber
(or that time passed), then for ``delay_s``. Discovery between two processes takes from
microseconds to ~1.5 s on this machine, and a volatile message sent before its subscriber matched
is lost; a node under use_sim_time that gets a message before its first ``/clock`` judges the
stamp against time zero.

Playing from ``start_s`` into the recording still delivers the latched topics' earlier samples
first (a localization started mid-way needs the beacon map that was published at the beginning).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .recording import (RecordingError, RecordingInfo, message_class, read_recording,
                        recording_info, select_topics)

NODE_NAME = 'beams_bag_player'
CLOCK_TOPIC = '/clock'


def publisher_qos(topic) -> QoSProfile:
    """The QoS of a player publisher for a recorded topic (recording.TopicInfo)."""
    if topic.latched:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, min(topic.count, 1000)),
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.BEST_EFFORT if topic.best_effort
                      else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def check_play(path: str | Path, topics: Iterable[str] | None, rate: float = 1.0,
               start_s: float = 0.0, delay_s: float = 0.0, clock_hz: float = 100.0,
               wait_for_subscribers_s: float = 0.0) -> tuple[RecordingInfo, list[str]]:
    """Validate a play request before anything starts: (recording info, topics to play);
    RecordingError naming the option or the path otherwise."""
    for option, value in (('--rate', rate), ('--clock-hz', clock_hz)):
        if not value > 0:
            raise RecordingError(f'{option} {value:g}: must be > 0')
    for option, value in (('--start', start_s), ('--delay', delay_s),
                          ('--wait-for-subscribers', wait_for_subscribers_s)):
        if not value >= 0:
            raise RecordingError(f'{option} {value:g}: must be >= 0')
    info = recording_info(path)
    if info.message_count == 0:
        raise RecordingError(f'{info.path}: the recording holds no message')
    if start_s > info.duration_s:
        raise RecordingError(f'--start {start_s:g}: beyond the end of {info.path} '
                             f'({info.duration_s:.3f} s long)')
    names = [t for t in select_topics(info, topics) if t != CLOCK_TOPIC]
    for t in names:
        message_class(info.topics[t].type)
    return info, names


@dataclass
class PlayResult:
    published: dict[str, int] = field(default_factory=dict)
    clock_messages: int = 0
    waited_s: float = 0.0          # for subscribers (wait_for_subscribers_s)
    wall_s: float = 0.0
    drain_s: float = 0.0           # waiting for the last acknowledgements
    recording_s: float = 0.0       # span of recording time played
    interrupted: bool = False

    def as_dict(self) -> dict:
        return {'published': dict(sorted(self.published.items())),
                'messages': sum(self.published.values()), 'clock_messages': self.clock_messages,
                'waited_s': round(self.waited_s, 3), 'wall_s': round(self.wall_s, 3),
                'drain_s': round(self.drain_s, 3),
                'recording_s': round(self.recording_s, 3), 'interrupted': self.interrupted}


class Player(Node):
    """Publishers for the selected topics of a recording and ``/clock``; ``play()`` runs it."""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None, rate: float = 1.0,
                 start_s: float = 0.0, delay_s: float = 1.0, clock_hz: float = 100.0,
                 wait_for_subscribers_s: float = 0.0, node_name: str = NODE_NAME,
                 **kwargs) -> None:
        from rosgraph_msgs.msg import Clock

        self.info, names = check_play(path, topics, rate, start_s, delay_s, clock_hz,
                                      wait_for_subscribers_s)
        classes = {t: message_class(self.info.topics[t].type) for t in names}
        super().__init__(node_name, **kwargs)
        self.topics = names
        self.rate, self.start_s, self.delay_s, self.clock_hz = rate, start_s, delay_s, clock_hz
        self.wait_for_subscribers_s = wait_for_subscribers_s
        self.unmatched: list[str] = []
        self.pubs = {t: self.create_publisher(classes[t], t, publisher_qos(self.info.topics[t]))
                     for t in names}
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10)
        self._clock_msg = Clock()
        self._last_clock_ns = -1
        self.result = PlayResult(published={t: 0 for t in names})

    def message_total(self) -> int:
        return sum(self.info.topics[t].count for t in self.topics)

    def _publish_clock(self, t_ns: int) -> None:
        t_ns = max(t_ns, self._last_clock_ns)          # never backwards
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock_pub.publish(self._clock_msg)
        self._last_clock_ns = t_ns
        self.result.clock_messages += 1

    def play(self, should_stop: Callable[[], bool] = lambda: False,
             on_message: Callable[[int], None] | None = None) -> PlayResult:
        """Publish the recording (blocking); ``should_stop`` is polled at least every clock tick,
        ``on_message(n)`` is told after every n published messages (progress bars)."""
        t0 = self.info.start_ns + int(round(self.start_s * 1e9))
        period = 1.0 / self.clock_hz
        # Discovery time for the subscribers, the clock already at the start of the time line.
        # Discovery between processes takes from microseconds to ~1.5 s here: a message sent
        # before its subscriber matched is lost (volatile topics), hence the optional wait.
        # The delay runs after that wait: a publisher matched its subscriber before the
        # subscriber matched it back (asymmetric discovery) and the first clock ticks can be
        # lost, so subscribers get a running clock before the first (latched) message.
        begin = time.monotonic()
        wait_end = begin + self.wait_for_subscribers_s
        delay_end = None
        while not should_stop():
            now = time.monotonic()
            if delay_end is None:
                self.unmatched = [t for t, p in [*self.pubs.items(),
                                                 (CLOCK_TOPIC, self.clock_pub)]
                                  if p.get_subscription_count() == 0]
                if now >= wait_end or not self.unmatched:
                    delay_end = now + self.delay_s
                    self.result.waited_s = now - begin
            if delay_end is not None and now >= delay_end:
                break
            self._publish_clock(t0)
            time.sleep(period)
        latched_before = [t for t in self.topics if self.info.topics[t].latched]
        if self.start_s > 0 and latched_before:
            for m in read_recording(self.info.path, latched_before, stop_ns=t0, raw=True):
                self.pubs[m.topic].publish(m.message)
                self.result.published[m.topic] += 1
        wall0 = time.monotonic()
        next_tick = wall0
        last_ns = t0
        for m in read_recording(self.info.path, self.topics, start_ns=t0, raw=True):
            due = wall0 + (m.stamp_ns - t0) * 1e-9 / self.rate
            while True:
                now = time.monotonic()
                if should_stop():
                    self.result.interrupted = True
                    break
                if now >= next_tick:
                    # the time line as the wall clock says, but never past the next message
                    self._publish_clock(min(m.stamp_ns,
                                            t0 + int((now - wall0) * self.rate * 1e9)))
                    next_tick = now + period
                if now >= due:
                    break
                time.sleep(max(0.0, min(due, next_tick) - now))
            if self.result.interrupted:
                break
            if m.stamp_ns > self._last_clock_ns:
                self._publish_clock(m.stamp_ns)
            self.pubs[m.topic].publish(m.message)
            self.result.published[m.topic] += 1
            last_ns = m.stamp_ns
            if on_message is not None:
                on_message(1)
        self.result.wall_s = time.monotonic() - wall0
        self.result.recording_s = (last_ns - t0) * 1e-9
        t_drain = time.monotonic()
        self._drain()
        self.result.drain_s = time.monotonic() - t_drain
        return self.result

    def _drain(self, timeout_s: float = 2.0) -> None:
        """Wait (bounded) until the reliable subscribers acknowledged the last messages: a
        publisher destroyed right after its last publish can lose the tail in flight."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout_s
        for pub in self.pubs.values():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
