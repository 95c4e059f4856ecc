"""Runs the densebody program in a background process and follows its progress.

No bpy here: the runner is plain Python so it can be tested outside Blender.
"""

import os
import shutil
import stat
import subprocess
import sys
import threading

# The add-on folder; a packaged zip (tools/package.sh) puts the program in bin/ and
# its model files in share/densebody/ here, the layout the program searches beside
# itself (docs/install.md).
ADDON_DIR = os.path.dirname(os.path.abspath(__file__))
EXE_NAME = "densebody.exe" if sys.platform == "win32" else "densebody"
# The model files the program needs, relative to share/densebody/.
DATA_FILES = (
    "densebody_default.safetensors",
    os.path.join("pose", "pose_detection.onnx"),
    os.path.join("pose", "pose_landmark_heavy.onnx"),
)
VERSION_TIMEOUT_S = 30


class DensebodyNotFound(RuntimeError):
    pass


def bundled_binary(addon_dir=ADDON_DIR):
    """The program bundled with the add-on (bin/densebody), or None."""
    path = os.path.join(addon_dir, "bin", EXE_NAME)
    return path if os.path.isfile(path) else None


def missing_data(binary):
    """The model files missing beside `binary` (its ../share/densebody/), for a
    bundled program; empty when all are there."""
    share = os.path.join(os.path.dirname(os.path.dirname(binary)), "share", "densebody")
    return [f for f in DATA_FILES if not os.path.isfile(os.path.join(share, f))]


def _make_executable(path):
    # Blender extracts extension zips without Unix permissions: restore the x bit.
    if os.name == "posix" and not os.access(path, os.X_OK):
        try:
            mode = os.stat(path).st_mode
            os.chmod(path, mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        except OSError as e:
            raise DensebodyNotFound(f"the bundled densebody program {path!r} is not executable and cannot be made so: {e}") from e


def find_binary(configured="", addon_dir=ADDON_DIR):
    """The densebody program: the path set in the add-on preferences, else the
    program bundled with the add-on, else `densebody` on PATH."""
    if configured:
        path = os.path.abspath(os.path.expanduser(configured))
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
        raise DensebodyNotFound(f"densebody program {path!r} (add-on preferences) does not exist or is not executable")
    bundled = bundled_binary(addon_dir)
    if bundled:
        _make_executable(bundled)
        return bundled
    found = shutil.which("densebody")
    if not found:
        raise DensebodyNotFound(
            "no densebody program: this add-on zip has none bundled and none is on PATH; "
            "install the zip for your platform (densebody_importer-<version>-<platform>.zip) "
            "or set the program's path in the add-on preferences"
        )
    return found


_checked = {}


def check_binary(path):
    """Runs `path --version`; returns its version line, or raises DensebodyNotFound
    saying why the program cannot run. Cached per file (path, size, mtime)."""
    try:
        st = os.stat(path)
    except OSError as e:
        raise DensebodyNotFound(f"densebody program {path!r}: {e}") from e
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _checked:
        _checked[key] = _run_version(path)
    ok, text = _checked[key]
    if not ok:
        raise DensebodyNotFound(text)
    return text


def _run_version(path):
    try:
        p = subprocess.run(
            [path, "--version"],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=VERSION_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return False, f"densebody program {path!r} does not answer `--version` within {VERSION_TIMEOUT_S} s"
    except OSError as e:
        # e.g. a binary for another platform (Exec format error) or no permission.
        return False, f"densebody program {path!r} cannot run on this system: {e}"
    line = p.stdout.strip().splitlines()[0] if p.stdout.strip() else ""
    if p.returncode != 0 or not line.startswith("densebody"):
        err = (p.stderr.strip().splitlines() or [f"exit code {p.returncode}"])[-1]
        return False, f"densebody program {path!r} does not run (`--version`: {err})"
    return True, line


def resolve(configured="", addon_dir=ADDON_DIR):
    """The program to run, checked: (path, version line, problem with its model
    files or ""). Raises DensebodyNotFound with a message for the user."""
    path = find_binary(configured, addon_dir)
    version = check_binary(path)
    problem = ""
    if path == bundled_binary(addon_dir):
        gone = missing_data(path)
        if gone:
            problem = "model files missing beside the bundled program: " + ", ".join(gone)
    return path, version, problem


def status(configured="", addon_dir=ADDON_DIR):
    """For the preferences panel: (ok, text) about the program that will be used."""
    try:
        path, version, problem = resolve(configured, addon_dir)
    except DensebodyNotFound as e:
        return False, str(e)
    where = "bundled" if path == bundled_binary(addon_dir) else ("preferences" if configured else "PATH")
    if problem:
        return False, f"{version} ({where}, {path}): {problem}"
    return True, f"{version} ({where}, {path})"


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
