"""The external-controller client for the examples: aero2.external from the installed module (or
PYTHONPATH=build/python), else — in a source tree without a build — straight from its file, which needs only
the standard library."""
import importlib.util
import os
import sys

try:
    from aero2.external import serve  # noqa: F401
except ImportError:
    _path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python", "aero2", "external.py")
    _spec = importlib.util.spec_from_file_location("aero2_external", _path)
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules["aero2_external"] = _mod  # dataclasses look their module up
    _spec.loader.exec_module(_mod)
    serve = _mod.serve
