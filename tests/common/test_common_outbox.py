"""The disk outbox: the last events kept, in order, the old ones and the unreadable ones left out."""

import os
import time
from pathlib import Path

from aura.common.outbox import DiskOutbox
from aura.common.schemas import Control


def test_the_last_events_are_kept_in_order_and_read_back_by_a_new_process(tmp_path: Path) -> None:
    box = DiskOutbox(tmp_path / "out", keep=3)
    for seq in range(5):
        box.add(Control(command="nominal", nominal=True, seq=seq))
    again = DiskOutbox(tmp_path / "out", keep=3)  # the restarted service
    assert [c.seq for c in again.recent(Control)] == [2, 3, 4]
    again.add(Control(command="nominal", nominal=False, seq=5))  # numbered after what is there
    assert [c.seq for c in again.recent(Control)] == [3, 4, 5]


def test_old_and_unreadable_events_are_not_put_again(tmp_path: Path) -> None:
    box = DiskOutbox(tmp_path, keep=8, replay_s=60.0)
    box.add(Control(command="nominal", nominal=True, seq=1))
    box.add(Control(command="nominal", nominal=True, seq=2))
    first, second = sorted(tmp_path.glob("*.event"))
    past = time.time() - 3600.0
    os.utime(first, (past, past))  # written an hour ago: history, not news
    (tmp_path / "000000000099.event").write_bytes(b"\x00garbage")
    assert [c.seq for c in box.recent(Control)] == [2]
    assert second.exists()
