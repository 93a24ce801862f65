#!/usr/bin/env python3
"""Every Catch2 test case of aero2_tests must be runnable by ctest under its name.

catch_discover_tests registers each TEST_CASE as a ctest entry named after it; CMake lists are ';'-separated,
so a name with ';' is cut there, the entry filters on the cut name, Catch matches nothing ("No tests ran")
and ctest counts it passed. Sixteen tests never ran that way. This check lists the names from the binary
and fails on any that ctest cannot carry: ';', or a leading/trailing space (trimmed), or ',' at the start.

    scripts/check_test_names.py build/bin/aero2_tests
"""
import subprocess
import sys


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    out = subprocess.run([sys.argv[1], "--list-test-names-only"], capture_output=True, text=True)  # exit: the count
    names = [line for line in out.stdout.splitlines() if line.strip()]
    bad = [n for n in names if ";" in n or n != n.strip() or n.startswith(",")]
    for n in bad:
        print(f"test name ctest cannot run as written: {n!r}", file=sys.stderr)
    print(f"{len(names)} test names, {len(bad)} that ctest would cut")
    return 1 if bad or len(names) < 100 else 0


if __name__ == "__main__":
    sys.exit(main())
