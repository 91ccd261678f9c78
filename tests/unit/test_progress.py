"""Progress bars of the long CLIs: on stderr only when asked (or on a terminal), never in the
--json output."""

import json

from beams_sensor import table2
from interfaces_py.progress import progress, progress_wanted
from irlps_receivers import precision_cli


def test_bar_only_when_asked_or_on_a_terminal(capsys):
    assert progress_wanted(True) and not progress_wanted(False)
    assert not progress_wanted(None)             # pytest's captured stderr is no terminal
    with progress(3, 'quiet', None) as step:
        step(1)
    assert capsys.readouterr().err == ''
    with progress(3, 'shown', True) as step:
        for _ in range(3):
            step(1)
    assert 'shown' in capsys.readouterr().err


def test_table2_json_stays_clean_with_a_progress_bar(capsys):
    assert table2.main(['--turns', '20', '--windows', '3', '--json', '--progress']) == 0
    out, err = capsys.readouterr()
    assert set(json.loads(out)) == {'C_k', 'C5', 'C5b', 'C5c'}
    assert 'beams-table2' in err and '/24' in err      # 4 codes x 3 windows x (MC + exact)
    assert table2.main(['--turns', '20', '--windows', '3', '--json']) == 0
    out, err = capsys.readouterr()
    json.loads(out)
    assert err == ''


def test_precision_sweep_json_stays_clean_with_a_progress_bar(capsys):
    args = ['--sweep', '--samples', '200', '--json']
    assert precision_cli.main(args + ['--progress']) == 0
    out, err = capsys.readouterr()
    assert len(json.loads(out)['curves']) == 3
    assert 'irlps-precision --sweep' in err and '/3 ' in err       # tqdm may skip redraws
    assert precision_cli.main(args) == 0
    assert capsys.readouterr().err == ''
