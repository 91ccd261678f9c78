"""Helpers shared by the integration tests: wait on conditions with deadlines, never fixed sleeps."""

from __future__ import annotations

import time
from typing import Callable

def spin_until(executor, predicate: Callable[[], bool], timeout_s: float,
               what: str = 'condition') -> None:
    """Spin ``executor`` until ``predicate()`` is true; AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        executor.spin_once(timeout_sec=0.02)


class Collector:
    """Subscription callback that keeps every message it receives."""

    def __init__(self) -> None:
        self.messages: list = []

    def __call__(self, msg) -> None:
        self.messages.append(msg)

    def __len__(self) -> int:
        return len(self.messages)


def params_from_file(path, node_key: str) -> dict:
    """The ``ros__parameters`` of ``node_key`` (e.g. '/**/localization') in a ROS params file,
    merged over its ``/**`` section, so in-process tests run a node with its shipped config."""
    import yaml

    doc = yaml.safe_load(open(path))
    params = dict((doc.get('/**') or {}).get('ros__parameters', {}))
    params.update((doc.get(node_key) or {}).get('ros__parameters', {}))
    return params
