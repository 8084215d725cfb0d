# File: run_tests.py
# Runs one test class of test_client.py for ctest. Without Debian's python3-grpcio,
# python3-protobuf or python3-numpy (or without the built package on PYTHONPATH) it
# exits 77, which ctest reports as skipped, naming what is missing; with
# RADIOSITY_REQUIRE_PYTHON=1 (CI) a missing module fails the test instead.
#
#   python3 run_tests.py CLASS [unittest arguments]
import importlib
import os
import sys
import unittest

SKIPPED = 77


def missing_modules():
    missing = []
    for module, package in (("grpc", "python3-grpcio"), ("google.protobuf", "python3-protobuf"),
                            ("numpy", "python3-numpy"),
                            ("radiosity_client", "the built package (PYTHONPATH=build/python)")):
        try:
            importlib.import_module(module)
        except ImportError as e:
            missing.append(f"{module} ({package}): {e}")
    return missing


def main():
    if len(sys.argv) < 2:
        print("usage: run_tests.py CLASS [unittest arguments]", file=sys.stderr)
        return 2
    missing = missing_modules()
    if missing:
        required = os.environ.get("RADIOSITY_REQUIRE_PYTHON") == "1"
        verdict = "FAILED (RADIOSITY_REQUIRE_PYTHON=1)" if required else "SKIPPED"
        print(f"{verdict}: the Python client's tests need " + "; ".join(missing),
              file=sys.stderr)
        return 1 if required else SKIPPED
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    names = [f"test_client.{sys.argv[1]}"]
    suite = unittest.defaultTestLoader.loadTestsFromNames(names)
    result = unittest.TextTestRunner(verbosity=2).run(suite)
    return 0 if result.wasSuccessful() else 1


if __name__ == "__main__":
    sys.exit(main())
