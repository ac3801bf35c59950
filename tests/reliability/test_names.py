"""Issue 18, cases 4 and 5: a topic map that is not UTF-8, and one output under two spellings."""

from __future__ import annotations

from pathlib import Path

import pytest

from dualres.data.atomic import OutputBusyError, OutputLock, lock_path
from dualres.data.errors import UsageError
from dualres.data.topic_map import load_topic_map


def test_a_topic_map_that_is_not_utf8_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "topics.toml"
    path.write_bytes(b'[topics]\nimage_left = "/zed/\xff\xfe"\n')
    with pytest.raises(UsageError, match=r"topics\.toml: the topic map is not UTF-8 \(byte 0xff"):
        load_topic_map(path)


def test_a_symlink_to_an_output_shares_its_lock(tmp_path: Path) -> None:
    real = tmp_path / "annS"
    real.mkdir()
    link = tmp_path / "annSlink"
    link.symlink_to(real)
    assert lock_path(link) == lock_path(real) == tmp_path / ".annS.lock"
    assert lock_path(tmp_path / "x" / ".." / "annS") == lock_path(real)
    with OutputLock(real), pytest.raises(OutputBusyError, match="in use by another run"):
        OutputLock(link).acquire()


def test_a_symlink_loop_given_to_viz_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from dualres.viz.cli import main

    loop = tmp_path / "loop.mcap"
    loop.symlink_to(loop)
    assert main([str(loop), "--save", str(tmp_path / "out.rrd")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"dualres-viz: error: {loop}: a symlink loop (the link leads back to itself); "
        "give the log's real path\n"
    )
