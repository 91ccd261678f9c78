"""Progress bars of long command-line work (Table II, Monte Carlo sweeps, replay), defined once.

A bar is drawn (tqdm, on stderr) only when stderr is a terminal, or when asked (``--progress``);
never on stdout, so ``--json`` output and pipes stay clean. Disabled, it costs a no-op call.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import Callable, Iterator


def progress_wanted(flag: bool | None) -> bool:
    """``--progress`` (True) / ``--no-progress`` (False) / unset (None: only on a terminal)."""
    if flag is not None:
        return flag
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def add_progress_arguments(parser) -> None:
    """``--progress`` / ``--no-progress`` on an argparse parser (dest ``progress``)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--progress', dest='progress', action='store_true', default=None,
                       help='draw a progress bar on stderr (default: only when stderr is a '
                            'terminal)')
    group.add_argument('--no-progress', dest='progress', action='store_false',
                       help='never draw a progress bar')


@contextmanager
def progress(total: int | None, desc: str, enabled: bool | None = None,
             unit: str = 'it') -> Iterator[Callable[[int], None]]:
    """``with progress(n, 'Table II') as step: ... step(1)``; a no-op when not wanted."""
    if not progress_wanted(enabled):
        yield lambda n=1: None
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
               leave=False)
    try:
        yield bar.update
    finally:
        bar.close()
