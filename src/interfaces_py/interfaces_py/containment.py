"""Containment of unexpected exceptions in node callbacks: no message can kill a node.

The input checks of each node are the first line (a malformed message is dropped with its named
reason); this is the net under them. rclpy lets an exception raised in a subscription, timer,
service or parameter callback propagate out of ``spin_once``, which ends the process. Every node
of the project derives from :class:`ContainedNode`, whose ``create_subscription``,
``create_timer``, ``create_service`` and parameter-callback registration wrap the callback in a
:class:`CallbackGuard`: an exception other than the deliberate ones (``ConfigError``: a node that
refuses to run, e.g. a beacon whose id is taken; rclpy's shutdown) is counted under
``internal_error`` (per callback), logged with the input that caused it (throttled per callback:
the first one with its traceback, then at most one line per ``throttle_s``), and the input is
dropped; the node goes on. Each node adds :meth:`CallbackGuard.report` to its ``/diagnostics``
status: ``internal_error`` counts and level ERROR once one happened (it is a bug to fix, and each
one the fuzzer finds gets its own fix and test).
"""

from __future__ import annotations

import functools
import time
import traceback
from collections import Counter
from typing import Any, Callable

from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .diagnostics import ERROR
from .errors import ConfigError
from .wire import WireError, decoder_for, wire_decoding_enabled

# Exceptions that are decisions, not accidents: passed through to the runner (exit 2 for a
# ConfigError, clean stop for rclpy's external shutdown).
_PASS_THROUGH = (ConfigError, ExternalShutdownException)

_MAX_INPUT_TEXT = 2000     # characters of the offending input in the log line
_MAX_ITEMS = 8             # elements shown of a long sequence (PointCloud2 data, covariance)


def describe_input(value: Any, depth: int = 0) -> str:
    """A bounded text of a callback argument (a ROS message: its fields, long arrays cut), so the
    log shows what caused the error without dumping a whole point cloud."""
    if depth > 6:
        return '...'
    fields = getattr(value, 'get_fields_and_field_types', None)
    if callable(fields):
        inner = ', '.join(f'{name}={describe_input(getattr(value, name, None), depth + 1)}'
                          for name in fields())
        return f'{type(value).__name__}({inner})'
    if type(value).__name__ == 'Parameter' and hasattr(value, 'value'):    # rclpy's
        return f'Parameter({value.name}={value.value!r})'
    if isinstance(value, (bytes, bytearray, memoryview)) or getattr(value, 'typecode', '') in \
            ('b', 'B'):     # PointCloud2.data is an array('B')
        raw = bytes(value)
        head = raw[:4 * _MAX_ITEMS].hex()
        return f'<{len(raw)} bytes: {head}{"..." if len(raw) > 4 * _MAX_ITEMS else ""}>'
    if isinstance(value, (list, tuple)) or type(value).__name__ in ('array', 'ndarray'):
        items = list(value[:_MAX_ITEMS]) if hasattr(value, '__getitem__') else []
        text = ', '.join(describe_input(v, depth + 1) for v in items)
        n = len(value)
        return f'[{text}{", ... (" + str(n) + " items)" if n > _MAX_ITEMS else ""}]'
    return repr(value)


class CallbackGuard:
    """Runs callbacks so that an unexpected exception is counted, logged (throttled) and
    contained. The log function and the clock are given (a node passes its logger)."""

    def __init__(self, log_error: Callable[[str], None], *, throttle_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._log = log_error
        self.throttle_s = float(throttle_s)
        self._clock = clock
        self.counts: Counter[str] = Counter()     # internal errors per callback label
        self.last: str = ''                       # the latest one, for diagnostics
        self._logged_at: dict[str, float] = {}
        self._unlogged: Counter[str] = Counter()
        self.undecodable: Counter[str] = Counter()  # payloads that are no valid CDR, per topic

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def wrap(self, fn: Callable, where: str,
             on_error: Callable[[BaseException, tuple], Any] | None = None) -> Callable:
        """``fn`` guarded; on an unexpected exception the call returns ``on_error(exc, args)``
        (None by default). ``functools.wraps`` keeps the signature visible: rclpy inspects a
        subscription callback's arity to decide whether to pass the message info."""

        @functools.wraps(fn)
        def guarded(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except _PASS_THROUGH:
                raise
            except Exception as exc:  # noqa: BLE001 - the point of the net
                self.record(where, exc, args)
                return on_error(exc, args) if on_error is not None else None

        return guarded

    def wrap_decoded(self, fn: Callable, where: str, decode: Callable[[bytes], Any]) -> Callable:
        """``fn`` guarded, taking the serialized message: ``decode(bytes)`` first (a
        :class:`~interfaces_py.wire.WireError` is a bad input, not a bug: counted in
        ``undecodable`` per topic, logged throttled, the message dropped), then ``fn(message)``
        under the guard."""
        guarded = self.wrap(fn, where)

        def decoded(data: bytes):
            try:
                msg = decode(data)
            except WireError as exc:
                self.undecodable[where] += 1
                if self._throttled(f'undecodable:{where}'):
                    return None
                self._log(f'dropped a message on {where}: {exc}')
                return None
            return guarded(msg)

        return decoded

    def _throttled(self, key: str) -> bool:
        """True when ``key`` was logged less than ``throttle_s`` ago; else notes it logged now."""
        now = self._clock()
        logged = self._logged_at.get(key)
        if logged is not None and now - logged < self.throttle_s:
            return True
        self._logged_at[key] = now
        return False

    def record(self, where: str, exc: BaseException, args: tuple = ()) -> None:
        """Count one internal error of callback ``where`` and log it unless throttled."""
        self.counts[where] += 1
        self.last = f'{where}: {type(exc).__name__}: {exc}'
        if self._throttled(where):
            self._unlogged[where] += 1
            return
        since = self._unlogged.pop(where, 0)
        text = (f'internal error in callback {where} (input dropped, node goes on): '
                f'{type(exc).__name__}: {exc}')
        if since:
            text += f' [{since} more in this callback since the last report]'
        shown = ', '.join(describe_input(a) for a in args)
        if len(shown) > _MAX_INPUT_TEXT:
            shown = shown[:_MAX_INPUT_TEXT] + '...'
        text += f'\ninput: {shown or "(none)"}\n' + ''.join(
            traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip()
        self._log(text)

    def values(self) -> dict[str, object]:
        """Diagnostic key/values: ``internal_error`` (total), per callback, the last one."""
        out: dict[str, object] = {'internal_error': self.total}
        out.update({f'internal_error.{where}': n for where, n in sorted(self.counts.items())})
        if self.last:
            out['internal_error.last'] = self.last
        if self.undecodable:
            out['undecodable'] = sum(self.undecodable.values())
            out.update({f'undecodable.{where}': n for where, n in sorted(self.undecodable.items())})
        return out

    def report(self, level: int, message: str, values: dict) -> tuple[int, str]:
        """Add :meth:`values` to a node's diagnostic ``values`` (in place) and return its level
        and message, raised to ERROR once an internal error happened."""
        values.update(self.values())
        if not self.total:
            return level, message
        return max(level, ERROR), f'internal error in callbacks ({self.total}, last: ' \
                                  f'{self.last}); {message}'


class ContainedNode(Node):
    """``rclpy.node.Node`` whose callbacks are all run under one :class:`CallbackGuard`.

    Use it as the base class of a node instead of ``Node``; nothing else changes. The guard is
    ``self.callback_guard`` (created on first use: ``Node.__init__`` already registers the
    parameter services)."""

    @property
    def callback_guard(self) -> CallbackGuard:
        guard = self.__dict__.get('_callback_guard')
        if guard is None:
            guard = CallbackGuard(lambda text: self.get_logger().error(text))
            self.__dict__['_callback_guard'] = guard
        return guard

    def create_subscription(self, msg_type, topic: str, callback: Callable, qos_profile,
                            **kwargs):
        """As ``Node.create_subscription``, the callback guarded. Unless ``raw`` is given, the
        message is taken serialized and decoded by :mod:`interfaces_py.wire` (half the CPU of
        rclpy's message objects; ``BEAMS_WIRE_DECODE=off`` takes rclpy's objects instead): the
        callback gets a message with the same fields."""
        decode = None
        if 'raw' not in kwargs and wire_decoding_enabled():
            decode = decoder_for(msg_type, topic)
        if decode is None:
            return super().create_subscription(
                msg_type, topic, self.callback_guard.wrap(callback, topic), qos_profile, **kwargs)
        return super().create_subscription(
            msg_type, topic, self.callback_guard.wrap_decoded(callback, topic, decode),
            qos_profile, raw=True, **kwargs)

    def create_timer(self, timer_period_sec: float, callback: Callable, *args, **kwargs):
        label = f'timer:{getattr(callback, "__name__", "callback")}'
        return super().create_timer(timer_period_sec, self.callback_guard.wrap(callback, label),
                                    *args, **kwargs)

    def create_service(self, srv_type, srv_name: str, callback: Callable, **kwargs):
        # a failed request still gets its (empty) response: the client is not left waiting
        return super().create_service(
            srv_type, srv_name, self.callback_guard.wrap(
                callback, f'service:{srv_name}', lambda exc, args: args[1]), **kwargs)

    def _wrapped_parameter_callback(self, kind: str, callback: Callable,
                                    on_error: Callable[[BaseException, tuple], Any]) -> Callable:
        wrapped = self.__dict__.setdefault('_wrapped_parameter_callbacks', {})
        wrapped[callback] = self.callback_guard.wrap(callback, f'parameters:{kind}', on_error)
        return wrapped[callback]

    def _unwrapped(self, callback: Callable) -> Callable:
        return self.__dict__.get('_wrapped_parameter_callbacks', {}).pop(callback, callback)

    def add_on_set_parameters_callback(self, callback: Callable) -> None:
        # an internal error refuses the change (rclpy keeps the old values), with the reason
        super().add_on_set_parameters_callback(self._wrapped_parameter_callback(
            'on_set', callback, lambda exc, args: SetParametersResult(
                successful=False, reason=f'internal error: {type(exc).__name__}: {exc}')))

    def add_pre_set_parameters_callback(self, callback: Callable) -> None:
        super().add_pre_set_parameters_callback(self._wrapped_parameter_callback(
            'pre_set', callback, lambda exc, args: list(args[0])))

    def add_post_set_parameters_callback(self, callback: Callable) -> None:
        super().add_post_set_parameters_callback(self._wrapped_parameter_callback(
            'post_set', callback, lambda exc, args: None))

    def remove_on_set_parameters_callback(self, callback: Callable) -> None:
        super().remove_on_set_parameters_callback(self._unwrapped(callback))

    def remove_pre_set_parameters_callback(self, callback: Callable) -> None:
        super().remove_pre_set_parameters_callback(self._unwrapped(callback))

    def remove_post_set_parameters_callback(self, callback: Callable) -> None:
        super().remove_post_set_parameters_callback(self._unwrapped(callback))
