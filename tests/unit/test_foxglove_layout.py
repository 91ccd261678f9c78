"""config/foxglove_layout.json: a Foxglove layout whose panels all exist and whose topics are the
system's own (a renamed topic would leave a panel silently empty)."""

import json
import re
from pathlib import Path

from interfaces_py import topics

LAYOUT = Path(__file__).resolve().parents[2] / 'config' / 'foxglove_layout.json'
SYSTEM_TOPICS = {t if t.startswith('/') else '/' + t
                 for t in vars(topics).values() if isinstance(t, str) and not t.startswith('_')
                 and re.fullmatch(r'/?[a-z_/]+', t)} | {'/rosout'}


def _leaves(node):
    if isinstance(node, str):
        yield node
    else:
        yield from _leaves(node['first'])
        yield from _leaves(node['second'])


def test_layout_panels_and_topics():
    doc = json.loads(LAYOUT.read_text())
    panels = doc['configById']
    assert sorted(_leaves(doc['layout'])) == sorted(panels)
    three_d = panels['3D!beams']
    assert three_d['followTf'] == 'map'
    shown = {t for t, s in three_d['topics'].items() if s['visible']}
    assert {'/markers', '/irlps/coverage', '/localization/pose'} <= shown
    assert three_d['topics']['/localization/pose']['showCovariance'] is True
    named = set(three_d['topics'])
    for key, cfg in panels.items():
        for path in cfg.get('paths', []):
            named.add(re.match(r'(/[a-z_/]+?)\.', path['value']).group(1))
        if 'topicToRender' in cfg:
            named.add(cfg['topicToRender'])
    assert named <= SYSTEM_TOPICS, named - SYSTEM_TOPICS
    assert three_d['publish']['poseEstimateTopic'] == '/' + topics.INITIAL_POSE
