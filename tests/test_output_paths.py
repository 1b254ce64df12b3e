"""What every ``--out``, ``--report``, ``--video``, ``--figure`` and ``DEST`` is checked for before a script
works: a path that is not a regular file or folder (a device, a FIFO, a socket), a symlink loop, a
dangling symlink and a path that is not valid UTF-8 are refused with a message naming the flag, and
nothing is created (every script's run of these is in ``test_bad_inputs.py``)."""

from __future__ import annotations

import os
import pathlib
import socket
from collections.abc import Callable, Iterator

import pytest
from script_runs import tree

from qw_warp.checks import check_output_dir, check_output_file
from qw_warp.errors import ConfigError
from qw_warp.files import read_json


@pytest.fixture
def odd_paths(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[pathlib.Path]:
    """``tmp_path`` as the working folder, holding a FIFO, a socket, a dangling symlink, a symlink
    loop, a regular file and a folder."""
    monkeypatch.chdir(tmp_path)
    os.mkfifo("fifo")
    server = socket.socket(socket.AF_UNIX)
    server.bind("socket")
    os.symlink("nowhere", "dangling")
    os.symlink("loop-b", "loop-a")
    os.symlink("loop-a", "loop-b")
    pathlib.Path("file.json").write_text("{}")
    pathlib.Path("folder").mkdir()
    with server:
        yield tmp_path


NOT_UTF8 = os.fsdecode(b"caf\xe9")
REFUSED = [
    ("/dev/null", "is a character device"),
    ("fifo", "is a FIFO (named pipe)"),
    ("socket", "is a socket"),
    ("dangling", "dangling is a dangling symlink (to nowhere"),
    ("dangling/report", "is a dangling symlink"),
    ("loop-a", "loop-a is a symlink loop"),
    ("loop-a/report", "is a symlink loop"),
    (NOT_UTF8, "the path is not valid UTF-8"),
    (f"{NOT_UTF8}/report", "the path is not valid UTF-8"),
]


@pytest.mark.parametrize("check", [check_output_dir, check_output_file])
@pytest.mark.parametrize(("path", "message"), REFUSED)
def test_odd_output_paths_are_refused_and_nothing_is_made(
    odd_paths: pathlib.Path, check: Callable[[pathlib.Path, str], None], path: str, message: str
) -> None:
    before = tree(odd_paths)
    with pytest.raises(ConfigError, match="^--out ") as refused:
        check(pathlib.Path(path), "--out")
    assert message in str(refused.value)
    assert tree(odd_paths) == before


def test_ordinary_outputs_pass(odd_paths: pathlib.Path) -> None:
    check_output_file(pathlib.Path("file.json"), "--out")  # replaced when written
    check_output_file(pathlib.Path("folder/new.json"), "--out")
    check_output_dir(pathlib.Path("folder"), "--out")
    check_output_dir(pathlib.Path("new/deeper"), "--out")
    os.symlink("folder", "link")
    check_output_dir(pathlib.Path("link"), "--out")  # a symlink to a folder is that folder
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        check_output_file(pathlib.Path("folder"), "--out")
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        check_output_dir(pathlib.Path("file.json"), "--out")


@pytest.mark.parametrize(
    ("path", "message"),
    [
        ("fifo", "--report fifo is a FIFO (named pipe), not a JSON file"),
        ("/dev/zero", "--report /dev/zero is a character device, not a JSON file"),
        ("socket", "is a socket, not a JSON file"),
        ("loop-a", "Too many levels of symbolic links"),
        ("dangling", "No such file or directory"),
    ],
)
def test_a_json_input_that_is_not_a_file_is_refused_unread(
    odd_paths: pathlib.Path, path: str, message: str
) -> None:
    """Reading a FIFO (or /dev/zero) would never end: a JSON input must be a regular file."""
    with pytest.raises(ConfigError, match="^--report ") as refused:
        read_json(pathlib.Path(path), "--report")
    assert message in str(refused.value)
