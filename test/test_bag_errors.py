"""Bad bags given to ``agvpm play`` and ``agvpm bag info``: one line on stderr, a non-zero
exit status, never a traceback. The bags are made with ``rosbags``' writer and then damaged."""

from __future__ import annotations

import pathlib

import pytest
from mcap.reader import make_reader
from test_bag_support import platform_command, run_tool, typestore, write_rosbags_bag

from agvpm_testing import ROOT

pytestmark = pytest.mark.system

T0 = 1_700_000_000_000_000_000
COMMAND = 'agvpm_msgs/msg/PlatformCommand'


def _good(path: pathlib.Path, n: int = 200) -> pathlib.Path:
    store = typestore()
    write_rosbags_bag(path, [('/platform/command', COMMAND, T0 + i * 1_000_000,
                              platform_command(store, float(i))) for i in range(n)], store)
    return path


def _only_mcap(bag: pathlib.Path) -> pathlib.Path:
    (path,) = bag.glob('*.mcap')
    return path


def make_bags(tmp: pathlib.Path) -> dict[str, tuple[pathlib.Path, str]]:
    """``{case: (bag path, text the error line must contain)}``."""
    store = typestore()
    bags: dict[str, tuple[pathlib.Path, str]] = {}
    bags['missing'] = (tmp / 'no_such_bag', 'no such file')
    (tmp / 'empty_dir').mkdir()
    bags['empty directory'] = (tmp / 'empty_dir', 'not a bag')
    (tmp / 'empty.mcap').write_bytes(b'')
    bags['empty file'] = (tmp / 'empty.mcap', 'empty file')
    (tmp / 'notes.mcap').write_text('not a bag at all\n')
    bags['not an mcap file'] = (tmp / 'notes.mcap', 'not an MCAP file')

    truncated = _good(tmp / 'truncated')
    path = _only_mcap(truncated)
    path.write_bytes(path.read_bytes()[:path.stat().st_size // 2])
    bags['truncated'] = (truncated, 'truncated')

    corrupt = _good(tmp / 'corrupt')
    path = _only_mcap(corrupt)
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[0]
    raw = bytearray(path.read_bytes())
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    raw[mid:mid + 64] = bytes(64)
    path.write_bytes(bytes(raw))
    bags['corrupt chunk'] = (corrupt, 'corrupt')

    footer = _good(tmp / 'bad_footer')
    path = _only_mcap(footer)
    raw = bytearray(path.read_bytes())
    raw[-30:-10] = b'\xff' * 20  # summary offsets point nowhere
    path.write_bytes(bytes(raw))
    bags['corrupt summary'] = (footer, 'bad_footer')

    wrong = tmp / 'wrong_type'
    string = store.types['std_msgs/msg/String']
    write_rosbags_bag(wrong, [('/platform/command', 'std_msgs/msg/String', T0 + i, string(
        data='hello')) for i in range(5)], store)
    bags['wrong type'] = (wrong, 'wrong type')

    changed = tmp / 'changed_definition'
    text, _ = store.generate_msgdef(COMMAND, ros_version=2)
    text = text.replace('bool has_jerk', 'bool has_jerk\nfloat64 extra_field', 1)
    write_rosbags_bag(changed, [('/platform/command', COMMAND, T0 + i,
                                 platform_command(store, float(i))) for i in range(5)], store,
                      msgdefs={COMMAND: text})
    bags['changed definition'] = (changed, 'differs from the installed one')

    unknown = tmp / 'unknown_type'
    point = store.types['geometry_msgs/msg/Point']
    write_rosbags_bag(unknown, [('/platform/command', 'geometry_msgs/msg/Point', T0 + i,
                                 point(x=1.0, y=2.0, z=3.0)) for i in range(5)], store)
    bags['other type on a suite topic'] = (unknown, 'wrong type')

    no_topic = tmp / 'no_topic'
    write_rosbags_bag(no_topic, [('/elsewhere', COMMAND, T0 + i,
                                  platform_command(store, 0.0)) for i in range(5)], store)
    bags['no replayable topic'] = (no_topic, 'give --topics')

    empty_bag = tmp / 'no_messages'
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(empty_bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.add_connection('/platform/command', COMMAND, typestore=store)
    bags['bag without messages'] = (empty_bag, 'no messages')
    return bags


# cases `bag info` must refuse too (the others are valid bags, or need the player's checks)
INFO_ERRORS = {'missing', 'empty directory', 'empty file', 'not an mcap file', 'truncated',
               'corrupt summary'}


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[pathlib.Path, str]]:
    return make_bags(tmp_path_factory.mktemp('bad_bags'))


def _one_line_error(args: tuple[str, ...], expected: str) -> None:
    res = run_tool(*args)
    assert res.returncode != 0, res.stdout
    assert 'Traceback' not in res.stderr and 'Traceback' not in res.stdout
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert expected in lines[0], lines[0]


@pytest.mark.parametrize('case', ['missing', 'empty directory', 'empty file',
                                  'not an mcap file', 'truncated', 'corrupt chunk',
                                  'corrupt summary', 'wrong type', 'changed definition',
                                  'other type on a suite topic', 'no replayable topic',
                                  'bag without messages'])
def test_player_rejects_bad_bag_in_one_line(bags: dict[str, tuple[pathlib.Path, str]],
                                            case: str) -> None:
    path, expected = bags[case]
    _one_line_error(('agvpm_bringup.tools.play', str(path), '--wait-subscribers', '0'),
                    expected)


@pytest.mark.parametrize('case', sorted(INFO_ERRORS))
def test_bag_info_rejects_bad_bag_in_one_line(bags: dict[str, tuple[pathlib.Path, str]],
                                              case: str) -> None:
    path, expected = bags[case]
    res = run_tool('agvpm_bringup.tools.bag', 'info', str(path))
    assert res.returncode != 0 and 'Traceback' not in res.stderr + res.stdout
    (line,) = res.stderr.strip().splitlines()
    assert expected in line


@pytest.mark.parametrize('case', ['wrong type', 'changed definition', 'bag without messages'])
def test_bag_info_describes_valid_bags_the_player_refuses(
        bags: dict[str, tuple[pathlib.Path, str]], case: str) -> None:
    path, _ = bags[case]
    res = run_tool('agvpm_bringup.tools.bag', 'info', str(path))
    assert res.returncode == 0, res.stderr
    assert '/platform/command' in res.stdout


def test_recover_refuses_what_is_not_a_bag(bags: dict[str, tuple[pathlib.Path, str]]) -> None:
    for case in ('missing', 'empty file', 'not an mcap file'):
        path, expected = bags[case]
        _one_line_error(('agvpm_bringup.tools.bag', 'recover', str(path)), expected)


def test_good_bag_plays_and_reports(tmp_path: pathlib.Path) -> None:
    bag = _good(tmp_path / 'good', n=20)
    res = run_tool('agvpm_bringup.tools.play', str(bag), '--wait-subscribers', '0')
    assert res.returncode == 0, res.stderr
    assert 'published 20 messages on 1 topics' in res.stderr
    info = run_tool('agvpm_bringup.tools.bag', 'info', str(bag))
    assert info.returncode == 0 and 'Count: 20' in info.stdout


@pytest.mark.parametrize('rate', ['nan', 'inf', '0', '-1'])
def test_player_refuses_a_rate_that_is_not_a_positive_number(rate: str) -> None:
    """--rate nan ended in a ValueError traceback after the wait; --rate inf published the
    whole bag at once (the controller then refused a third of it as repeated stamps)."""
    res = run_tool('agvpm_bringup.tools.play', str(ROOT / 'bags' / 'paper_maneuver_1'),
                   '--rate', rate, '--wait-subscribers', '0')
    assert res.returncode == 2, res.stderr
    assert '--rate must be finite and > 0' in res.stderr and 'Traceback' not in res.stderr
