"""The README's layout tables are rendered from interfaces_py.layouts and must not go stale."""

import importlib.util
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_readme_layout_tables_are_current():
    spec = importlib.util.spec_from_file_location('render_layouts',
                                                  REPO / 'tools' / 'render_layouts.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = (REPO / 'README.md').read_text()
    assert mod.rendered(text) == text, 'run: .venv/bin/python tools/render_layouts.py'
