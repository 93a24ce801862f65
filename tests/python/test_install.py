"""cmake --install puts the aero2 package where the interpreter finds it, and aero2-import-sb3 in bin/."""
import os
import subprocess
import sys
import tempfile
import unittest

import aero2  # noqa: F401  (the build tree's; a missing module fails, never skips)

SRC = os.environ["AERO2_SOURCE_DIR"]
BIN = os.environ["AERO2_BIN_DIR"]


class Install(unittest.TestCase):
    def test_installed_package_imports_and_runs(self):
        build = os.path.dirname(BIN)
        with tempfile.TemporaryDirectory() as prefix:
            subprocess.run(["cmake", "--install", build, "--prefix", prefix], check=True,
                           stdout=subprocess.DEVNULL)
            site = os.path.join(prefix, "lib", f"python{sys.version_info.major}.{sys.version_info.minor}",
                                "dist-packages")
            self.assertTrue(os.path.isfile(os.path.join(site, "aero2", "__init__.py")))
            env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
            env["PYTHONPATH"] = site
            code = ("import aero2, sys; p = aero2.Policy(sys.argv[1]); print(aero2.__file__, p.activation)")
            r = subprocess.run([sys.executable, "-c", code,
                                os.path.join(prefix, "share/aero2/policies/ppo_paper.safetensors")],
                               env=env, capture_output=True, text=True, cwd=prefix)
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertTrue(r.stdout.startswith(site), r.stdout)
            self.assertIn("tanh", r.stdout)
            importer = os.path.join(prefix, "bin", "aero2-import-sb3")
            out = os.path.join(prefix, "p.safetensors")
            r = subprocess.run([sys.executable, importer, os.path.join(SRC, "tests/data/sb3/tanh_64_64.zip"), out],
                               capture_output=True, text=True)
            self.assertEqual(r.returncode, 0, r.stderr)
            self.assertTrue(os.path.isfile(out))


if __name__ == "__main__":
    unittest.main()
