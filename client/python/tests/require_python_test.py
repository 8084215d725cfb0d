# File: require_python_test.py
# run_tests.py's verdict when the client's modules are missing: ctest's "skipped" (exit
# 77, naming what is missing) by default, a failure with RADIOSITY_REQUIRE_PYTHON=1 (CI).
# The modules are made missing by running the interpreter with -S -I (no site-packages,
# no PYTHONPATH), which hides Debian's dist-packages and the built package.
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def verdict(require):
    env = dict(os.environ)
    env.pop("RADIOSITY_REQUIRE_PYTHON", None)
    if require:
        env["RADIOSITY_REQUIRE_PYTHON"] = "1"
    done = subprocess.run([sys.executable, "-S", "-I", os.path.join(HERE, "run_tests.py"),
                           "OptionsTest"], capture_output=True, text=True, env=env, timeout=60)
    return done.returncode, done.stderr


def main():
    failures = []
    code, err = verdict(require=False)
    if code != 77 or "SKIPPED" not in err or "grpc (python3-grpcio)" not in err:
        failures.append(f"without RADIOSITY_REQUIRE_PYTHON: exit {code}, stderr {err!r}")
    code, err = verdict(require=True)
    if code != 1 or "FAILED (RADIOSITY_REQUIRE_PYTHON=1)" not in err or "numpy" not in err:
        failures.append(f"with RADIOSITY_REQUIRE_PYTHON=1: exit {code}, stderr {err!r}")
    for f in failures:
        print("FAIL: " + f, file=sys.stderr)
    if not failures:
        print("ok: skipped without the modules, failed when they are required")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
