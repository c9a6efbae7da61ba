"""The set-up of the sweep's local workers: Ctrl-C and the closing races stay quiet,
real errors do not."""

from __future__ import annotations

import subprocess
import sys

_CHILD = r"""
import io, logging, signal
from uvms_cosim.studies import sweep_worker
out = io.StringIO()
log = logging.getLogger("distributed.worker")
log.addHandler(logging.StreamHandler(out))
log.propagate = False
sweep_worker.dask_setup(None)
log.error("Failed to communicate with scheduler during heartbeat.")
log.warning("Scheduler was unaware of this worker; shutting down.")
log.error("Compute Failed")
print(repr(out.getvalue()), signal.getsignal(signal.SIGINT) is signal.SIG_IGN)
"""


def test_worker_hides_only_the_races_of_a_closing_scheduler():
    # In a child: the set-up ignores SIGINT in the process it runs in.
    done = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "'Compute Failed\\n' True\n"
