"""The twin's tlog reader on a log with frames no vehicle sends: rejected and counted, time never back."""

import itertools
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from aura.services.twin.tlog import read_tlog
from aura.sim.config import SimSettings
from aura.sim.run import build


def test_implausible_and_replayed_frames_never_become_samples(tmp_path: Path) -> None:
    log = tmp_path / "dive.tlog"
    link = build(SimSettings(seed=2)).link
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with log.open("wb") as out:
        def write(buf: bytes) -> None:
            out.write(round((1.7e9 + link.sim.t) * 1e6).to_bytes(8, "big") + buf)

        for step in range(500):  # 10 s
            for msg in link.step():
                write(link.encode(msg))
            ms = round(link.sim.t * 1000)
            if step % 50 == 25:
                write(mavlink.MAVLink_attitude_message(ms + 1, 1e38, 0, 0, 0, 0, 0).pack(mav))
                write(mavlink.MAVLink_attitude_message(max(0, ms - 8000), 0.0, 0, 0, 0, 0, 0).pack(mav))
    found = read_tlog(str(log))
    assert len(found.samples) > 50
    assert all(abs(s.values["roll"].value) < 3.2 for s in found.samples if "roll" in s.values)
    assert all(a.t < b.t for a, b in itertools.pairwise(found.samples))
    assert found.counts["bad_frame"] == 10
    assert found.counts["off_clock"] >= 6  # the replayed ones once the clock is 5 s on
