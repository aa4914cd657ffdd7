"""Ctrl-C and SIGTERM during a study run, on one clean path (:data:`INTERRUPTIONS`): the running
notebook's kernel is interrupted, no further cell runs, and :class:`Interrupted` reaches the
runner, which removes the notebook's scratch folder and publishes nothing of it."""

import contextlib
import os
import signal
import threading

from jupyter_client import AsyncKernelManager


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal: SIGINT (Ctrl-C) or SIGTERM; ``signum`` is its number and
    ``notebook`` the notebook it stopped, when one was running."""

    def __init__(self, signum, notebook=None):
        super().__init__(signum)
        self.signum, self.notebook = signum, notebook

    def message(self):
        """The one line for the command line."""
        name = signal.Signals(self.signum).name
        if self.notebook is None:
            return f"interrupted by {name}"
        return f"interrupted by {name} while {self.notebook} ran: its scratch folder removed, nothing of it published"


class StopBeforeCell(Exception):
    """Raised before a notebook's next cell when an interruption is pending: papermill then
    stops and shuts its kernel down as after any error."""


class Interruptions:
    """SIGINT and SIGTERM, both on the clean path of a Ctrl-C. Inactive until :meth:`handled`;
    a signal the process inherited as ignored (a background job's SIGINT) stays ignored.

    While a notebook executes (:meth:`watching`), a signal interrupts the kernel's running
    cell (its process group gets SIGINT: the kernel runs in a session of its own, out of a
    terminal's Ctrl-C; a kernel still starting is left to start, as SIGINT would kill it in
    mid-import) and stops the notebook before its next cell, so that papermill returns and
    shuts the kernel down as usual; :meth:`raise_pending` then raises :class:`Interrupted`.
    Inside :meth:`deferred` blocks (publishing a report) the signal waits for the block's end.
    Anywhere else, or at a second signal, :class:`Interrupted` is raised at once. Only the main
    thread takes part: the handlers run there.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.deferring = 0
        self.executing = False
        self.kernel_manager = None  # of the notebook executing, once papermill has made it
        self.kernel_ready = False   # its kernel has started: papermill has begun the cells
        self.pending = None

    @staticmethod
    def _in_main_thread():
        return threading.current_thread() is threading.main_thread()

    def _on_signal(self, signum, frame):
        # No lock here: the handler runs between two bytecodes of the main thread, which may hold it.
        if self.deferring:
            self.pending = self.pending or signum
            return
        if self.executing and self.pending is None:
            self.pending = signum
            self._interrupt_kernel()
            return
        raise Interrupted(signum)

    def _interrupt_kernel(self):
        """Send SIGINT to the process group of the kernel running the cells, if there is one."""
        group = getattr(getattr(self.kernel_manager, "provisioner", None), "pgid", None)
        if group and self.kernel_ready:
            with contextlib.suppress(OSError):  # the kernel has just exited
                os.killpg(group, signal.SIGINT)

    @contextlib.contextmanager
    def handled(self):
        """Install the handlers for the ``with`` block (in the main thread only) and restore the
        previous ones after it."""
        if not self._in_main_thread():
            yield
            return
        previous = {number: signal.getsignal(number) for number in self.SIGNALS}
        for number, handler in previous.items():
            if handler is not signal.SIG_IGN:
                signal.signal(number, self._on_signal)
        try:
            yield
        finally:
            self.pending = None
            for number, handler in previous.items():
                signal.signal(number, signal.SIG_DFL if handler is None else handler)  # None: set outside Python

    @contextlib.contextmanager
    def watching(self):
        """Mark the ``with`` block as a notebook's execution (see the class docstring)."""
        if not self._in_main_thread():
            yield
            return
        self.executing = True
        try:
            yield
        finally:
            self.executing, self.kernel_manager, self.kernel_ready = False, None, False

    def stop_before_cell(self, **_):
        """papermill's ``on_cell_start`` hook: no further cell once an interruption is pending."""
        if not self._in_main_thread():
            return
        if self.pending is not None:
            raise StopBeforeCell(f"interrupted by {signal.Signals(self.pending).name}")
        self.kernel_ready = True

    def raise_pending(self):
        """Raise :class:`Interrupted` if a signal came while the notebook executed."""
        if self.pending is not None and self._in_main_thread():
            signum, self.pending = self.pending, None
            raise Interrupted(signum)

    @contextlib.contextmanager
    def deferred(self):
        """Hold back a signal until the ``with`` block ends, then raise it."""
        if not self._in_main_thread():
            yield
            return
        self.deferring += 1
        try:
            yield
        finally:
            self.deferring -= 1
            if not self.deferring:
                self.raise_pending()


INTERRUPTIONS = Interruptions()


class StudyKernelManager(AsyncKernelManager):
    """The kernel manager of a notebook the study runs (papermill's default, otherwise): it
    makes itself known to :data:`INTERRUPTIONS`, so that Ctrl-C can interrupt its kernel."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        if INTERRUPTIONS.executing and threading.current_thread() is threading.main_thread():
            INTERRUPTIONS.kernel_manager = self
