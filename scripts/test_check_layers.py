#!/usr/bin/env python3
"""The layer check must fail when it should: runs scripts/check_layers.py on a temporary copy of the product
folders, first unchanged (exit 0), then with one deliberate bad edge at a time (exit 1 naming the file and
line, or 2 for a folder outside LAYERS). A ctest entry (tests/CMakeLists.txt); exit 0 when every case behaves.
"""
import pathlib
import shutil
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
import check_layers  # noqa: E402  (the layer list itself)

FOLDERS = [f[:-2] if f.endswith("/*") else f for _, folders in check_layers.LAYERS for f in folders]


def run(root):
    p = subprocess.run([sys.executable, str(HERE / "check_layers.py"), "--root", str(root)],
                       capture_output=True, text=True)
    return p.returncode, p.stdout + p.stderr


def copy_tree(dst):
    for f in FOLDERS:
        shutil.copytree(REPO / f, dst / f, dirs_exist_ok=True, ignore=shutil.ignore_patterns("build*", "*.png", "*.safetensors"))


def append_after_includes(path, line):
    lines = path.read_text().splitlines()
    last = max(i for i, l in enumerate(lines) if l.startswith("#include"))
    lines.insert(last + 1, line)
    path.write_text("\n".join(lines) + "\n")
    return last + 2  # the 1-based line of the inserted include


CASES = [
    # (what, file to change, the line to add, expected exit code, text the message must hold)
    ("a backend includes the daemon (upward)", "hal/src/backend.cpp",
     '#include "aero2/daemon/plant_service.hpp"', 1, "hal/src/backend.cpp:{line}: hal/ includes daemon/"),
    ("a public header of the ground includes the wiring (upward)", "config/include/aero2/config/config_node.hpp",
     '#include "aero2/system/system_config.hpp"', 1, "config_node.hpp:{line}: config/ includes system/"),
    ("the HAL includes a controller (sideways, same layer)", "hal/src/sim_backend.cpp",
     '#include "aero2/controllers/controller.hpp"', 1, "hal/ includes controllers/, the same layer"),
    ("a controller header includes yaml-cpp", "controllers/include/aero2/controllers/lqi_controller.hpp",
     '#include <yaml-cpp/yaml.h>', 1, "lqi_controller.hpp:{line}: controllers/ includes yaml-cpp"),
    ("a controller leaf includes another leaf (sideways)", "controllers/ppo/src/ppo_controller.cpp",
     '#include "aero2/controllers/mpc_params.hpp"', 1,
     "ppo_controller.cpp:{line}: controllers/ppo/ includes controllers/mpc/, the same layer"),
    ("the controllers' core includes a leaf (upward)", "controllers/src/lqi_controller.cpp",
     '#include "aero2/controllers/ppo_policy.hpp"', 1,
     "lqi_controller.cpp:{line}: controllers/ includes controllers/ppo/, a higher layer"),
    ("a public header of the MPC includes Ipopt", "controllers/mpc/include/aero2/controllers/mpc_solver.hpp",
     '#include <IpTNLP.hpp>', 1, "mpc_solver.hpp:{line}: a public header of controllers/mpc/ includes Ipopt"),
    ("the loop core includes the logger (RT path)", "rt/src/control_loop.cpp",
     '#include <spdlog/spdlog.h>', 1, "rt/src/control_loop.cpp:{line}: rt/ includes the logger"),
]


def main():
    failures = 0
    with tempfile.TemporaryDirectory() as tmp:
        clean = pathlib.Path(tmp) / "clean"
        copy_tree(clean)
        code, out = run(clean)
        if code != 0:
            print(f"FAIL the unchanged copy: exit {code}\n{out}")
            failures += 1
        for i, (what, rel, text, want, message) in enumerate(CASES):
            root = pathlib.Path(tmp) / f"case{i}"
            copy_tree(root)
            line = append_after_includes(root / rel, text)
            code, out = run(root)
            expected = message.format(line=line)
            ok = code == want and expected in out
            print(f"{'ok  ' if ok else 'FAIL'} {what}: exit {code}" + ("" if ok else f", wanted {want} and "
                                                                     f"'{expected}' in:\n{out}"))
            failures += not ok
        # An upward link in CMake: the CAN library linking the HAL.
        root = pathlib.Path(tmp) / "link"
        copy_tree(root)
        cmake = root / "can" / "CMakeLists.txt"
        cmake.write_text(cmake.read_text().replace("PRIVATE aero2_warnings", "PRIVATE aero2_hal aero2_warnings"))
        code, out = run(root)
        ok = code == 1 and "can/CMakeLists.txt:" in out and "can/ links hal/" in out
        print(f"{'ok  ' if ok else 'FAIL'} an upward link (can → hal): exit {code}" + ("" if ok else f"\n{out}"))
        failures += not ok
        # A new folder with public headers that nobody placed in LAYERS.
        root = pathlib.Path(tmp) / "unknown"
        copy_tree(root)
        (root / "widgets" / "include" / "aero2" / "widgets").mkdir(parents=True)
        code, out = run(root)
        ok = code == 2 and "widgets/: has public headers but is not in LAYERS" in out
        print(f"{'ok  ' if ok else 'FAIL'} a folder outside LAYERS: exit {code}" + ("" if ok else f"\n{out}"))
        failures += not ok
    print(f"{failures} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
