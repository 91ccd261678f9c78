#!/usr/bin/env python3
"""Rewrite the record-layout tables of README.md from interfaces_py.layouts (the one definition).

    .venv/bin/python tools/render_layouts.py          # update README.md in place
    .venv/bin/python tools/render_layouts.py --check  # exit 1 if README.md is stale
"""

import sys
from pathlib import Path

from interfaces_py.layouts import render_markdown

BEGIN, END = '<!-- layouts:begin -->', '<!-- layouts:end -->'


def rendered(text: str) -> str:
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f'{head}{BEGIN}\n{render_markdown()}\n{END}{tail}'


def main() -> int:
    readme = Path(__file__).resolve().parents[1] / 'README.md'
    text = readme.read_text()
    new = rendered(text)
    if '--check' in sys.argv:
        return 0 if new == text else 1
    readme.write_text(new)
    return 0


if __name__ == '__main__':
    sys.exit(main())
