"""Run the package's executables as separate processes, found the way ``ros2 run`` finds them.

Used by the ``demo`` executable (there is no ``launch`` package here) and by the tests::

    from reldist_ros.bench.processes import launched

    with launched("controller", params={"robot": "lwr"}) as controller:
        controller.wait_for("ready", timeout=20.0)
        ...
    assert controller.returncode == 0, controller.output()

The executable is ``<prefix of reldist_ros>/lib/reldist_ros/<name>``, the prefix coming from
the ament index (AMENT_PREFIX_PATH, set by ``. scripts/env.sh`` or ``source install/setup.bash``).
On leaving the ``with`` block the process gets SIGINT (what Ctrl-C sends, and what rclpy turns
into a clean shutdown), up to ``stop_timeout`` seconds to exit, then SIGKILL. Should this
process die without that (SIGKILL, a crash), Linux sends each child SIGTERM
(``PR_SET_PDEATHSIG``): a benchmark killed in its middle leaves no sim or controller behind.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import os
import re
import signal
import subprocess
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

PACKAGE = "reldist_ros"


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _libc_prctl() -> Any:
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # not Linux: children may outlive a killed parent
        return None


_PRCTL = _libc_prctl()  # looked up here, not in the forked child


def _die_with_parent(parent: int) -> None:
    """In the forked child, before exec: SIGTERM when the parent dies (kept across exec)."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # it died before the prctl
        os.kill(os.getpid(), signal.SIGTERM)


def cpu_seconds(pid: int | None = None) -> float:
    """CPU time (user + system) [s] of process ``pid`` (None: this one) so far; nan if unknown."""
    if pid is None:
        return time.process_time()
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
    except (OSError, IndexError, ValueError):
        return math.nan


class NotBuiltError(RuntimeError):
    """The package, or one of its executables, is not installed where ``ros2 run`` looks."""


def exe_path(name: str) -> Path:
    """Path of the installed executable ``name``, as ``ros2 run reldist_ros <name>`` runs it.

    Raises:
        NotBuiltError: reldist_ros is not on AMENT_PREFIX_PATH, or has no such executable.
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError as exc:
        raise NotBuiltError(
            f"package {PACKAGE!r} is not on AMENT_PREFIX_PATH="
            f"{os.environ.get('AMENT_PREFIX_PATH', '')!r}: run `bash scripts/setup.sh` and "
            "`. scripts/env.sh` (or `source install/setup.bash` in a colcon workspace)"
        ) from exc
    path = prefix / "lib" / PACKAGE / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        lib_dir = prefix / "lib" / PACKAGE
        have = sorted(p.name for p in lib_dir.iterdir()) if lib_dir.is_dir() else []
        raise NotBuiltError(
            f"no executable {name!r} at {path} (installed: {have}); is it in setup.py's "
            "EXECUTABLES, and was the package rebuilt (`bash scripts/setup.sh`)?"
        )
    return path


def strip_ros_args(args: Sequence[str]) -> list[str]:
    """The arguments before a trailing ``--ros-args ...`` (``ros2 run`` passes it through)."""
    args = list(args)
    return args[: args.index("--ros-args")] if "--ros-args" in args else args


# Plain scalars that YAML (as rcl reads -p values) takes for a bool, a null or a number.
_YAML_NOT_STRING = re.compile(r"(?i:y|yes|n|no|true|false|on|off|null|~)$|[-+]?(\.?[0-9].*|\.inf|\.nan)$")


def _yaml_string(value: str) -> str:
    """``value`` as a YAML scalar that reads back as that string (quoted when it must be)."""
    if value and not _YAML_NOT_STRING.match(value) and not any(c in value for c in "'\"[]{},:#&*!|>%@`"):
        return value
    return "'" + value.replace("'", "''") + "'"


def param_value(value: Any) -> str:
    """Format a Python value for ``-p name:=value`` (rcl parses it as YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(param_value(v) for v in value) + "]"
    if isinstance(value, str):
        return _yaml_string(value)
    return repr(value) if isinstance(value, float) else str(value)


def ros_command(
    name: str,
    *ros_args: str,
    params: Mapping[str, Any] | None = None,
    args: Sequence[str] = (),
) -> list[str]:
    """The argv of ``ros2 run reldist_ros NAME ARGS... --ros-args ROS_ARGS... -p k:=v ...``."""
    command = [str(exe_path(name)), *args]
    if ros_args or params:
        command.append("--ros-args")
        command.extend(ros_args)
        for key, value in (params or {}).items():
            command.extend(["-p", f"{key}:={param_value(value)}"])
    return command


class Launched:
    """A running executable whose stdout and stderr go to temporary files."""

    def __init__(
        self, command: list[str], env: Mapping[str, str] | None = None, cwd: str | Path | None = None
    ) -> None:
        """Start ``command`` with ``env`` added to this process's environment, in ``cwd``."""
        self.command = command
        # The child writes through its own append-mode handles; we read by path, so reading
        # never moves the child's write offset.
        self._dir = tempfile.TemporaryDirectory(prefix=f"{PACKAGE}_{Path(command[0]).name}_")
        self.log_paths = {which: Path(self._dir.name) / f"{which}.log" for which in ("stdout", "stderr")}
        self._closed_text: dict[str, str] | None = None
        full_env = dict(os.environ)
        full_env.setdefault("PYTHONUNBUFFERED", "1")
        if env:
            full_env.update(env)
        with self.log_paths["stdout"].open("ab") as out, self.log_paths["stderr"].open("ab") as err:
            self.proc = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=err,
                env=full_env,
                cwd=cwd,
                start_new_session=True,  # our SIGINT reaches it; a Ctrl-C meant for pytest does not
                # (the death signal is per thread: start a Launched from a thread that outlives it)
                preexec_fn=functools.partial(_die_with_parent, os.getpid()),
            )

    @property
    def returncode(self) -> int | None:
        """Exit code once the process has ended (negative: killed by that signal), else None."""
        return self.proc.poll()

    def _text(self, which: str) -> str:
        if self._closed_text is not None:
            return self._closed_text[which]
        return self.log_paths[which].read_bytes().decode(errors="replace")

    def stdout(self) -> str:
        """Everything written to stdout so far."""
        return self._text("stdout")

    def stderr(self) -> str:
        """Everything written to stderr so far."""
        return self._text("stderr")

    def output(self) -> str:
        """Stdout then stderr so far, for assertions and failure messages."""
        return self.stdout() + self.stderr()

    def wait_for(self, text: str, timeout: float = 20.0, poll: float = 0.05) -> None:
        """Block until ``text`` appears in the output.

        Raises:
            AssertionError: the process exited first, or ``timeout`` [s] passed; the message
                holds the output so far.
        """
        deadline = time.monotonic() + timeout
        while text not in self.output():
            if self.returncode is not None:
                raise AssertionError(
                    f"{self.command[0]} exited with {self.returncode} before printing {text!r}:\n"
                    + self.output()
                )
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"{self.command[0]} did not print {text!r} within {timeout} s:\n" + self.output()
                )
            time.sleep(poll)

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself and return its exit code.

        Raises:
            subprocess.TimeoutExpired: it still runs after ``timeout`` [s].
        """
        return self.proc.wait(timeout=timeout)

    def stop(self, timeout: float = 5.0) -> int:
        """SIGINT, up to ``timeout`` [s] to exit, then SIGKILL; return the exit code."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        # Whatever it started in its own session goes too.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        return self.proc.returncode

    def close(self) -> None:
        """Keep the output text in memory and delete the log files (call after :meth:`stop`)."""
        if self._closed_text is None:
            self._closed_text = {which: self._text(which) for which in self.log_paths}
            self._dir.cleanup()


@contextlib.contextmanager
def launched(
    name: str,
    *ros_args: str,
    params: Mapping[str, Any] | None = None,
    env: Mapping[str, str] | None = None,
    args: Sequence[str] = (),
    stop_timeout: float = 5.0,
) -> Iterator[Launched]:
    """Run executable ``name`` for the ``with`` block, then stop it (SIGINT, then SIGKILL).

    Args:
        name: an executable of setup.py's EXECUTABLES, e.g. ``"sim"``.
        *ros_args: extra arguments after ``--ros-args``, e.g. ``"-r", "__node:=sim2"``.
        params: node parameters, passed as ``-p key:=value``.
        env: variables added to (or overriding) this process's environment.
        args: plain arguments before ``--ros-args``.
        stop_timeout: seconds between SIGINT and SIGKILL.

    Yields:
        The running process; ``.output()`` and ``.returncode`` stay readable after the block.
    """
    process = Launched(ros_command(name, *ros_args, params=params, args=args), env=env)
    try:
        yield process
    finally:
        process.stop(timeout=stop_timeout)
        process.close()
