"""Set-up of the worker processes of the sweep's local Dask cluster.

Dask imports this module in each worker process it starts (``preload``) and calls
:func:`dask_setup`. The local cluster's workers share the terminal's process group,
so Ctrl-C reaches them as well as the command: they ignore it, and the command alone
answers it (it cancels the cases, closes the cluster and says how to resume),
instead of every worker printing a traceback. The cancelled cases are expected
then, so the worker's warning about each is not shown either, nor what a worker's
heartbeat logs when it meets the closing scheduler. Workers of a cluster
the user started themselves (``--scheduler``) are left alone.
"""

from __future__ import annotations

import logging
import signal
import threading

_CLOSING_RACES = ("Failed to communicate with scheduler during heartbeat",
                  "Scheduler was unaware of this worker")
"""What a worker logs when its heartbeat meets the scheduler the command is closing
(seen on a loaded machine after Ctrl-C); the command says what happened itself."""


def _not_a_closing_race(record: logging.LogRecord) -> bool:
    return not record.getMessage().startswith(_CLOSING_RACES)


def dask_setup(worker: object) -> None:
    """Ignore SIGINT in this worker process (Dask calls this once per worker)."""
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
    logging.getLogger("distributed.worker").addFilter(_not_a_closing_race)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
