"""The supervisor of `aura up` as a real process over stand-in children:
`python stand_in_up.py JSON STOP_TIMEOUT KILL_TIMEOUT [standby]`.

JSON maps each name to its argv; the children are whatever the test wants, the supervision is real.
"""

import json
import sys

from aura.common.logs import setup_logging
from aura.up import supervise

if __name__ == "__main__":
    setup_logging("INFO")
    supervise(json.loads(sys.argv[1]), stop_timeout=float(sys.argv[2]), kill_timeout=float(sys.argv[3]),
              standby=sys.argv[4:] == ["standby"])
