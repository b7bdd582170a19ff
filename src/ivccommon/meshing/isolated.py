"""Run a call in a child process, so that a native library aborting ends the child, not the caller.

Gmsh calls ``abort()`` on some inputs it cannot mesh (seen: "Invalid volume tag 1 in mesh size
calculation" on a wire surface whose facets cross). In a Celery worker that killed the worker
process; the job then stayed ``running`` until the broker's visibility timeout. Run in a child, the
abort becomes a :class:`~ivccommon.errors.MeshingError` naming the signal, which the mesher's retries
and the job's failure record handle like any other refusal.

The child is a fresh interpreter (:func:`answer_call`), not a fork: forking a
process whose OpenMP threads already ran can deadlock the child, and multiprocessing's ``spawn``
re-imports the caller's ``__main__``, which fails for a script read from stdin. The call and its
answer travel as pickles in a temporary directory; the child is killed if the caller stops waiting
(a time limit).
"""

from __future__ import annotations

import pickle
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from ivccommon.errors import MeshingError

Result = TypeVar("Result")
_CHILD = "import sys; from ivccommon.meshing.isolated import answer_call; answer_call(*sys.argv[1:])"


def in_child_process(what: str, function: Callable[..., Result], /, *args, **kwargs) -> Result:
    """``function(*args, **kwargs)`` computed in a child process (function, arguments and result pickled).

    An exception the function raises is raised here; a child that dies without an answer (a signal, an
    exit) raises MeshingError saying ``what`` crashed and how, with the end of its error output.
    """
    with tempfile.TemporaryDirectory(prefix="ivc-child-") as folder:
        call, answer = Path(folder) / "call.pickle", Path(folder) / "answer.pickle"
        call.write_bytes(pickle.dumps((function, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL))
        child = subprocess.Popen([sys.executable, "-c", _CHILD, str(call), str(answer)], stdin=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE)
        try:
            _, errors = child.communicate()
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        if not answer.is_file():
            tail = errors.decode(errors="replace").strip().splitlines()[-3:]
            raise MeshingError(f"{what} crashed ({_exit_reason(child.returncode)}) on this geometry"
                               + (": " + " / ".join(tail) if tail else ""))
        outcome, value = pickle.loads(answer.read_bytes())
    if outcome == "raised":
        raise value
    return value


def _exit_reason(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def answer_call(call: str, answer: str) -> None:
    """The child's side: compute the pickled call in file ``call``, pickle the outcome to file ``answer``."""
    function, args, kwargs = pickle.loads(Path(call).read_bytes())
    try:
        reply = ("returned", function(*args, **kwargs))
    except Exception as exc:  # noqa: BLE001 - every error goes back to the caller, who raises it
        reply = ("raised", exc)
    try:
        payload = pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # noqa: BLE001 - an answer that does not pickle still says what happened
        payload = pickle.dumps(("raised", MeshingError(f"{type(reply[1]).__name__}: {reply[1]} ({exc})")))
    partial = Path(answer).with_suffix(".partial")
    partial.write_bytes(payload)
    partial.replace(answer)  # whole or not at all
