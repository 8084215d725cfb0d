# File: server_process.py
# A radiosity-server child process for the Python client's tests: started on port 0 (the
# server picks a free port and prints "listening on HOST:PORT", as
# tests/service/cli_remote_test.sh reads it), stopped with SIGTERM at the end.
import os
import subprocess
import threading
import time


def binary(name):
    """A built program, from $RADIOSITY_BIN (ctest sets it to the build's bin folder)."""
    folder = os.environ.get("RADIOSITY_BIN")
    if not folder:
        raise RuntimeError("RADIOSITY_BIN is not set: run the tests with ctest")
    return os.path.join(folder, name)


class ServerProcess:
    """Starts radiosity-server with `args`; address is its HOST:PORT once it listens."""

    def __init__(self, *args, timeout=30.0):
        self.process = subprocess.Popen(
            [binary("radiosity-server"), "--listen", "127.0.0.1:0", "--threads", "2",
             "--log-level", "warn", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr_lines = []
        # Drain stderr so that a chatty server never blocks on a full pipe.
        self._drain = threading.Thread(target=self._read_stderr, daemon=True)
        self._drain.start()
        self.address = self._wait_for_listening(timeout)

    def _read_stderr(self):
        for line in self.process.stderr:
            self.stderr_lines.append(line)

    def _wait_for_listening(self, timeout):
        found = []

        def read():
            for line in self.process.stdout:
                if line.startswith("listening on "):
                    found.append(line[len("listening on "):].strip())
                    return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        reader.join(timeout)
        if not found:
            self.stop()
            raise RuntimeError("radiosity-server printed no listening line within "
                               f"{timeout} s; stderr: {''.join(self.stderr_lines)}")
        return found[0]

    def stop(self):
        """SIGTERM, then SIGKILL after 10 s; returns the exit status."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode


def wait_until(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)
