"""localcan paths (issue 20): every folder on the way checked, directories opened without following links.

Real directories, symlinks, owners and modes; the bus is the real ``LocalCanBus``.
"""

from __future__ import annotations

import os

import can
import pytest
from can import CanInitializationError

from woodctl.canbus.localcan import LocalCanBus, open_channel_directory

ROOT_ONLY = pytest.mark.skipif(os.geteuid() != 0, reason="chown to another user needs root")


@pytest.fixture
def top(tmp_path):
    t = tmp_path / "top"
    t.mkdir(mode=0o700)
    return t


def _join(path) -> LocalCanBus:
    return LocalCanBus(channel=str(path))


def test_absolute_channel_that_is_a_symlink_is_refused(top):
    real = top / "real"
    real.mkdir(mode=0o700)
    (top / "link").symlink_to(real)
    with pytest.raises(CanInitializationError, match=r"is not a directory \(a symlink or file\)"):
        _join(top / "link")


def test_group_writable_folder_on_the_way_is_refused_unless_sticky(top):
    mid = top / "mid"
    mid.mkdir()
    os.chmod(mid, 0o777)
    with pytest.raises(CanInitializationError, match=r"writable by group or other .*0777"):
        _join(mid / "chan")
    os.chmod(mid, 0o1777)                                  # like /tmp: others cannot rename our entries
    bus = _join(mid / "chan")
    bus.shutdown()


@ROOT_ONLY
def test_folder_owned_by_another_user_is_refused(top):
    mid = top / "theirs"
    mid.mkdir(mode=0o755)
    os.chown(mid, 12345, 12345)
    with pytest.raises(CanInitializationError, match="belongs to uid 12345, not to root or this user"):
        _join(mid / "chan")


@ROOT_ONLY
def test_channel_directory_owned_by_another_user_is_refused(top):
    chan = top / "chan"
    chan.mkdir(mode=0o700)
    os.chown(chan, 12345, 12345)
    with pytest.raises(CanInitializationError, match="belongs to uid 12345"):
        _join(chan)


def test_parent_that_is_a_file_is_one_can_error(top):
    (top / "file").write_text("x")
    with pytest.raises(CanInitializationError) as ei:
        _join(top / "file" / "chan")
    assert "\n" not in str(ei.value)


def test_directory_swapped_for_a_symlink_after_joining_is_not_followed(top):
    chan, moved, other = top / "chan", top / "moved", top / "other"
    a = _join(chan)
    try:
        foreign = _join(other)                             # a participant in another directory
        try:
            os.rename(chan, moved)                         # the swap: the name now points elsewhere
            chan.symlink_to(other)
            with pytest.raises(CanInitializationError, match="symlink"):
                _join(chan)                                # a newcomer through the swapped name is refused
            b = _join(moved)                               # one in the real directory still reaches a
            try:
                b.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
                m = a.recv(2.0)
                assert m is not None and m.arbitration_id == 0x181
                foreign.send(can.Message(arbitration_id=0x182, data=b"\x02", is_extended_id=False))
                assert a.recv(0.2) is None                 # nothing from the other directory reaches a
            finally:
                b.shutdown()
        finally:
            foreign.shutdown()
    finally:
        a.shutdown()


def test_open_channel_directory_returns_a_held_descriptor(top):
    path, fd = open_channel_directory(str(top / "held"))
    try:
        assert os.path.samestat(os.fstat(fd), os.stat(path))
        assert oct(os.fstat(fd).st_mode & 0o777) == oct(0o700)
    finally:
        os.close(fd)
