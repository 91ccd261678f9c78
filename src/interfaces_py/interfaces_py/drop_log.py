"""How a node reports a dropped input: counted once under its reason, logged, throttled.

The input gate (``interfaces_py.input_gate``) and the cores name why a message, or a record of
one, is dropped (``Drop``). Every node reports those drops the same way, through a
:class:`DropLog`: counted in the node's ``DropLedger`` — the ``/diagnostics`` keys
``<input>.dropped.<reason>`` and ``<input>.dropped_total`` — and logged as a warning with the
detail, throttled per (input, reason) so that a flood of one fault cannot hide another in the log
(one rclpy logger object per pair: rclpy throttles per object and call site).
"""

from __future__ import annotations

from typing import Iterable

import rclpy.logging

from .input_gate import Accepted, Drop, DropLedger, Rejected

__all__ = ['DropLog']


class DropLog:
    """The drops of one node: ``ledger`` counts them, ``node``'s logger name logs them."""

    def __init__(self, node, ledger: DropLedger, throttle_s: float = 5.0) -> None:
        self.ledger = ledger
        self.throttle_s = float(throttle_s)
        self._name = node.get_logger().name
        self._loggers: dict[tuple[str, str], object] = {}

    def drop(self, source: str, reason: str, detail: str = '', n: int = 1) -> None:
        """Count ``n`` dropped messages (or records) of input ``source`` under ``reason`` and
        log it (throttled per source and reason)."""
        self.ledger.count(source, reason, n)
        logger = self._loggers.get((source, reason))
        if logger is None:
            logger = rclpy.logging.get_logger(self._name)
            self._loggers[(source, reason)] = logger
        logger.warning(f'{source}: dropped {n} ({reason}){": " + detail if detail else ""}',
                       throttle_duration_sec=self.throttle_s)

    def drops(self, source: str, drops: Iterable[Drop]) -> None:
        """Report each of ``drops`` (an input gate's or a core's) under input ``source``."""
        for d in drops:
            self.drop(source, d.reason, d.detail, d.n)

    def admit(self, source: str, result: Accepted | Rejected) -> Accepted | None:
        """Report the drops of an ``InputGate`` result; the result when it passed, else None."""
        self.drops(source, result.drops)
        return result if result.ok else None
