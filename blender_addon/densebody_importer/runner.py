"""Runs the densebody program in a background process and follows its progress.

No bpy here: the runner is plain Python so it can be tested outside Blender.
"""

import os
import shutil
import subprocess
import threading


class DensebodyNotFound(RuntimeError):
    pass


def find_binary(configured=""):
    """The densebody program: the configured path, else `densebody` on PATH."""
    if configured:
        path = os.path.abspath(os.path.expanduser(configured))
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
        raise DensebodyNotFound(f"densebody program {path!r} (add-on preferences) does not exist or is not executable")
    found = shutil.which("densebody")
    if not found:
        raise DensebodyNotFound("the densebody program is not on PATH: set its path in the add-on preferences")
    return found


class Job:
    """One densebody run. `progress` (0..1) and `stage` follow the program's
    `progress: <fraction> <stage>` lines on stderr; `poll()` says when it ended."""

    def __init__(self, args, label=""):
        self.args = list(args)
        self.label = label
        self.progress = 0.0
        self.stage = "starting"
        self.stderr_lines = []
        self.stdout = ""
        self.returncode = None
        self._proc = subprocess.Popen(
            self.args,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            errors="replace",
        )
        self._err = threading.Thread(target=self._read_stderr, daemon=True)
        self._out = threading.Thread(target=self._read_stdout, daemon=True)
        self._err.start()
        self._out.start()

    def _read_stderr(self):
        for line in self._proc.stderr:
            line = line.rstrip("\n")
            if line.startswith("progress: "):
                parts = line.split(" ", 2)
                try:
                    self.progress = float(parts[1])
                    self.stage = parts[2] if len(parts) > 2 else ""
                except (IndexError, ValueError):
                    self.stderr_lines.append(line)
            else:
                self.stderr_lines.append(line)

    def _read_stdout(self):
        self.stdout = self._proc.stdout.read()

    def poll(self):
        """True once the process has ended and its output is read."""
        if self._proc.poll() is None:
            return False
        self._err.join()
        self._out.join()
        self.returncode = self._proc.returncode
        return True

    def wait(self):
        self._proc.wait()
        return self.poll()

    def cancel(self):
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()

    def error_text(self):
        """The program's own error message (its `error:` lines), else all of stderr."""
        errs = [line for line in self.stderr_lines if line.startswith("error:")]
        text = "\n".join(errs or self.stderr_lines[-5:]).strip()
        return text or f"densebody exited with code {self.returncode}"
