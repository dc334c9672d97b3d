"""SIGINT and SIGTERM as a request to stop, for the node executables (standard library only, so that an executable can
take the signals over before it imports rclpy, numpy and the message packages).

Python's own SIGINT handler raises KeyboardInterrupt wherever the main thread is. During the imports, which take a
second or more here, that is often inside a weakref callback of importlib's module locks: Python prints 'Exception
ignored in ...', drops the exception, and the process goes on as if the signal had never come (measured: a
controller still running 15 s after its SIGINT). SIGTERM's default ends the process with -15. A handler that raises
nothing cannot be lost that way, so the handler here only acts in two defined ways:

- before ROS is up (``defer`` not called yet) nothing exists that needs tearing down: the process exits 0 at once,
  after flushing its output;
- from ``defer`` on (just before ``rclpy.init``), the signal is noted; the loops and the waits of the nodes look at
  ``requested`` (or call ``check``), end, and the node is torn down in order (executor, node, context). Inside
  ``interruptible`` (a node's construction: up to a second of Python here, the controller's stability checks) the
  signal also raises Stopped at the main thread's next Python call, so that the construction ends at once; where
  Python drops that exception (inside a ``__del__``), the request stays noted and ends the process right after.
"""

import contextlib
import faulthandler
import os
import signal
import sys
import threading


class Stopped(BaseException):  # noqa: N818 (an end, not an error: like SystemExit, no 'except Exception' takes it)
    """Raised by ``StopRequest.check`` inside a long wait of start-up, so that the wait ends without a value; the
    entry path (``run_node``) takes it as the normal end of the process."""


def _exit_now(code: int = 0) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):  # closed, a broken pipe, or no stream at all
            pass
    os._exit(code)


def _set_handlers(handler) -> bool:
    """SIGINT and SIGTERM to ``handler``; False off the main thread, where Python cannot (threading is not imported
    for the check: it is 5 ms of the time before the handlers exist)."""
    try:
        for number in StopRequest.SIGNALS:
            signal.signal(number, handler)
    except ValueError:
        return False
    return True


class StopRequest:
    """The process's answer to SIGINT and SIGTERM (one per process: ``STOP``)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signal_number = None
        self._at_once = True
        self._installed = False
        self._interrupting = False

    @property
    def requested(self) -> bool:
        return self.signal_number is not None

    def _note(self, signal_number, _frame) -> None:
        self.signal_number = signal_number
        if self._at_once:
            _exit_now()
        if self._interrupting:
            sys.setprofile(self._raise_stopped)  # a handler's own exception could land where Python drops it

    def _raise_stopped(self, _frame, _event, _arg) -> None:
        sys.setprofile(None)
        raise Stopped

    def install(self) -> 'StopRequest':
        """Take over SIGINT and SIGTERM for the rest of the process (main thread only: elsewhere Python cannot, and
        the defaults stay). Installing twice changes nothing."""
        if not self._installed:
            self._installed = _set_handlers(self._note)
        return self

    def defer(self) -> 'StopRequest':
        """From now on a signal is only noted: ROS is coming up, and what it builds is torn down in order."""
        self._at_once = False
        return self

    @contextlib.contextmanager
    def interruptible(self):
        """A block that a signal ends with Stopped (see the module docstring); Stopped at once if one came before."""
        self._interrupting = True
        try:
            self.check()
            yield
        finally:
            self._interrupting = False
            if sys.getprofile() == self._raise_stopped:
                sys.setprofile(None)

    def check(self) -> None:
        """Raise Stopped if a stop was requested (for the waits of start-up that have no loop of their own)."""
        if self.requested:
            raise Stopped

    def ignore_from_now_on(self) -> None:
        """The process is ending: further signals are ignored. A second one is common (ros2 launch forwards SIGINT
        to a node that had it from the terminal's process group already), and Python's finalization puts Python-level
        handlers back to SIG_DFL, so without this it would kill the exiting process (-2, -15). SIG_IGN it keeps."""
        _set_handlers(signal.SIG_IGN)


class TeardownWatchdog:
    """Bounds the teardown of a node's middleware (executor, node, context), which a DDS deadlock inside
    ``destroy_node`` can block for ever: the main thread is then stuck in C, where no signal handler runs, and a
    signal, SIGTERM included, is only noted. At ``limit_s`` (wall) a Python thread prints every thread's stack and one
    line on stderr and ends the process with ``exit_code()``. A deadlock that holds the GIL keeps that thread from
    running: faulthandler then prints the stacks from C, TEARDOWN_GRACE_S later, and the end is left to SIGKILL
    (launch's last step). Only the middleware is under the bound: what a node must finish first (a recorder's bag)
    is done before ``start``."""

    def __init__(self, limit_s: float, name: str = 'node'):
        self.limit_s = limit_s
        self._name = name
        self._exit_code = None
        self._done = threading.Event()
        self._thread = None

    def start(self, exit_code=lambda: 0) -> None:
        """The teardown begins; ``exit_code()`` is the process's exit code should the watchdog end it. Once."""
        if self._thread is not None:
            return
        self._exit_code = exit_code
        faulthandler.dump_traceback_later(self.limit_s + TEARDOWN_GRACE_S, exit=False)  # the GIL held: from C
        self._thread = threading.Thread(target=self._watch, name='teardown-watchdog', daemon=True)
        self._thread.start()

    def cancel(self) -> None:
        """The teardown ended (or never began)."""
        self._done.set()
        if self._thread is not None:
            faulthandler.cancel_dump_traceback_later()

    def _watch(self) -> None:
        if self._done.wait(self.limit_s):
            return
        faulthandler.cancel_dump_traceback_later()
        try:
            code = int(self._exit_code())
        except Exception:  # noqa: BLE001 (the process is ending: its own exit code is all that can go wrong here)
            code = 1
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        print(f'[{self._name}] the middleware teardown did not end within {self.limit_s:g} s (every thread\'s stack '
              f'above): ending the process without it, exit {code}', file=sys.stderr, flush=True)
        _exit_now(code)


#: How much longer than its limit faulthandler waits before it prints the stacks from C (the watchdog's thread did
#: not run: the GIL is held), in s.
TEARDOWN_GRACE_S = 2.0

#: The one StopRequest of the process: the entry points install it, ``run_node`` defers it and its loops read it.
STOP = StopRequest()
