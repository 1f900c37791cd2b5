"""Packaging invariants: the core stays ROS-free, the four ament_python packages are well formed,
`pip install -e` exposes them correctly, and a real `colcon build` installs them."""

from __future__ import annotations

import ast
import configparser
import json
import os
import subprocess
import sys
import sysconfig
import time
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CORE = "agno_msgs_free_pkg"
ROS_PKGS = ("agno_estimator", "agno_controller", "agno_sim_node")
PACKAGES = (CORE, *ROS_PKGS)
CORE_SRC = REPO / CORE / CORE
PLOTTING = CORE_SRC / "plotting.py"
ROS_EXEC_DEPENDS = {"rclpy", "std_msgs", "geometry_msgs", "nav_msgs", "diagnostic_msgs", "trajectory_msgs",
                    "rosgraph_msgs"}
VENV_BIN = Path(sys.executable).parent
SKIP_DIRS = {"__pycache__", "build", "install", "log"}


# --------------------------------------------------------------------------- (a) the core is ROS-free

def _is_ros_module(name: str) -> bool:
    parts = name.split(".")
    top = parts[0]
    return (top in {"rclpy", "rcl", "rcl_interfaces", "builtin_interfaces", "rosidl_runtime_py", "launch",
                    "launch_ros", "ament_index_python"}
            or any(p.endswith(("_msgs", "_srvs", "_interfaces")) for p in parts))


def _is_matplotlib(name: str) -> bool:
    return name.split(".")[0] in {"matplotlib", "mpl_toolkits", "pylab"}


def _imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    """Absolute module names imported by ``import``/``from`` statements and literal dynamic imports."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                found.append((node.lineno, node.module))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if fname in {"import_module", "__import__"} and isinstance(node.args[0].value, str):
                found.append((node.lineno, node.args[0].value))
    return found


def _core_py_files() -> list[Path]:
    files = []
    for root, dirs, names in os.walk(REPO / CORE):
        dirs[:] = [d for d in dirs if d not in SKIP_DIRS and not d.startswith(".") and not d.endswith(".egg-info")]
        files += [Path(root, n) for n in names if n.endswith(".py")]
    return sorted(files)


def _core_module_names() -> list[str]:
    names = []
    for path in _core_py_files():
        rel = path.relative_to(REPO / CORE)
        if rel.parts[0] != CORE or path.stem == "__main__":
            continue  # setup.py is not a module; __main__ would run the CLI on import
        parts = list(rel.with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        names.append(".".join(parts))
    return names


def test_core_sources_import_no_ros_and_matplotlib_only_in_plotting():
    files = _core_py_files()
    assert len(files) > 5, f"walk found too few files under {REPO / CORE}: {files}"
    assert REPO / CORE / "setup.py" in files and CORE_SRC / "__init__.py" in files
    offences = []
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for lineno, mod in _imported_modules(tree):
            where = f"{path.relative_to(REPO)}:{lineno}: {mod}"
            if _is_ros_module(mod):
                offences.append(f"ROS import {where}")
            elif _is_matplotlib(mod) and path != PLOTTING:
                offences.append(f"matplotlib outside plotting.py {where}")
    assert not offences, "the core must stay ROS-free:\n" + "\n".join(offences)


def test_import_checker_is_not_blind():
    """Guard against the AST check passing vacuously: it must flag what it claims to flag."""
    src = ("import rclpy\nfrom geometry_msgs.msg import Twist\nimport rclpy.node as n\n"
           "import importlib\nimportlib.import_module('std_msgs.msg')\nimport matplotlib.pyplot as plt\n"
           "from . import model\nimport numpy\n")
    mods = [m for _, m in _imported_modules(ast.parse(src))]
    assert [m for m in mods if _is_ros_module(m)] == ["rclpy", "geometry_msgs.msg", "rclpy.node", "std_msgs.msg"]
    assert [m for m in mods if _is_matplotlib(m)] == ["matplotlib.pyplot"]
    assert not _is_ros_module(CORE) and not _is_ros_module(f"{CORE}.estimators")


def test_importing_every_core_module_leaves_rclpy_unloaded():
    modules = _core_module_names()
    assert len(modules) > 5 and CORE in modules and f"{CORE}.model" in modules, modules
    code = (
        "import importlib, json, sys\n"
        f"mods = {modules!r}\n"
        "for m in mods:\n"
        "    importlib.import_module(m)\n"
        f"print(json.dumps({{'file': sys.modules[{CORE!r}].__file__, 'loaded': sorted(sys.modules)}}))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO / CORE), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(result["file"]).resolve() == CORE_SRC / "__init__.py"
    ros_loaded = [m for m in result["loaded"] if _is_ros_module(m)]
    assert not ros_loaded, f"importing the core loaded ROS modules: {ros_loaded}"


# --------------------------------------------------------------------------- (b) well-formed packages

def _setup_py_name(setup_py: Path) -> str:
    tree = ast.parse(setup_py.read_text(encoding="utf-8"))
    consts = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name) and isinstance(n.value, ast.Constant)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "setup":
            (kw,) = [k for k in node.keywords if k.arg == "name"]
            return kw.value.value if isinstance(kw.value, ast.Constant) else consts[kw.value.id]
    raise AssertionError(f"no setup() call in {setup_py}")


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_is_well_formed_ament_python(pkg):
    root = REPO / pkg
    xml = ET.parse(root / "package.xml").getroot()
    assert xml.tag == "package" and xml.get("format") == "3"
    assert xml.findtext("name") == pkg
    assert xml.findtext("version") == "0.1.0"
    assert xml.findtext("license") == "Apache-2.0"
    assert (xml.findtext("description") or "").strip() and xml.find("maintainer").get("email")
    assert xml.findtext("export/build_type") == "ament_python"
    exec_deps = {e.text for e in xml.findall("exec_depend")}
    assert "python3-pytest" in {e.text for e in xml.findall("test_depend")}
    if pkg == CORE:
        assert {"python3-numpy", "python3-scipy"} <= exec_deps and not exec_deps & ROS_EXEC_DEPENDS
    else:
        assert ROS_EXEC_DEPENDS | {CORE} <= exec_deps

    assert _setup_py_name(root / "setup.py") == pkg
    marker = root / "resource" / pkg
    assert marker.is_file() and marker.stat().st_size == 0
    assert (root / pkg / "__init__.py").is_file()

    cfg = configparser.ConfigParser()
    cfg.read(root / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{pkg}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{pkg}"


def test_ros_skeletons_define_no_nodes_yet():
    for pkg in ROS_PKGS:
        tree = ast.parse((REPO / pkg / pkg / "__init__.py").read_text(encoding="utf-8"))
        assert ast.get_docstring(tree), pkg


def test_repo_root_is_not_a_python_project():
    assert not (REPO / "setup.py").exists()
    top = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert "project" not in top and "build-system" not in top
    assert "test/bench" in top["tool"]["pytest"]["ini_options"]["norecursedirs"]


# --------------------------------------------------------------------------- pip install -e (make venv)

def test_editable_install_puts_agno_sim_on_venv_path_and_resolves_from_repo_root():
    from importlib import metadata
    try:
        dist = metadata.distribution(CORE)
    except metadata.PackageNotFoundError:
        pytest.skip(f"{CORE} not pip-installed in {sys.prefix} (run `make venv`)")
    assert "agno-sim" in {ep.name for ep in dist.entry_points if ep.group == "console_scripts"}
    script = Path(sysconfig.get_path("scripts")) / "agno-sim"
    assert script.is_file() and os.access(script, os.X_OK), f"{script} missing: [develop] script_dir leaked?"
    # From the repo root the outer `agno_msgs_free_pkg/` dir is a namespace-package candidate; the
    # editable install must still win (setup.py's package_dir={"": "."} -> static .pth entry).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = "import sys, " + ", ".join(PACKAGES) + "; print('\\n'.join(sys.modules[p].__file__ for p in "
    code += repr(PACKAGES) + "))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    files = [Path(f).resolve() for f in proc.stdout.split()]
    assert files == [REPO / p / p / "__init__.py" for p in PACKAGES]


# --------------------------------------------------------------------------- (c) a real colcon build

@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory):
    colcon = VENV_BIN / "colcon"
    assert colcon.is_file(), f"colcon not found next to {sys.executable} (requirements.txt pins it)"
    base = tmp_path_factory.mktemp("colcon")
    before = {d for d in ("build", "install", "log") if (REPO / d).exists()}
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("COLCON", "AMENT_")) and k not in {"PYTHONPATH", "CMAKE_PREFIX_PATH"}}
    env.update(PATH=f"{VENV_BIN}{os.pathsep}{os.environ.get('PATH', '')}", COLCON_HOME=str(base / "colcon_home"))
    cmd = [str(colcon), "--log-base", str(base / "log"), "build", "--base-paths", str(REPO),
           "--build-base", str(base / "build"), "--install-base", str(base / "install"),
           "--event-handlers", "console_cohesion+"]
    start = time.monotonic()
    proc = subprocess.run(cmd, cwd=base, env=env, capture_output=True, text=True, timeout=600)
    elapsed = time.monotonic() - start
    print(f"colcon build took {elapsed:.1f} s")
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout}\n{proc.stderr}"
    assert f"Summary: {len(PACKAGES)} packages finished" in proc.stdout, proc.stdout
    assert {d for d in ("build", "install", "log") if (REPO / d).exists()} == before, "colcon wrote into the repo"
    return base / "install", env


def test_colcon_build_installs_all_four_packages(colcon_install):
    install, env = colcon_install
    built = {p.name for p in install.iterdir() if p.is_dir()}
    assert built == set(PACKAGES)
    site = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"
    for pkg in PACKAGES:
        prefix = install / pkg
        assert (prefix / "share/ament_index/resource_index/packages" / pkg).is_file()
        assert (prefix / "share" / pkg / "package.xml").is_file()
        assert (prefix / site / pkg / "__init__.py").is_file()
    script = install / CORE / "lib" / CORE / "agno-sim"
    assert script.is_file() and os.access(script, os.X_OK)
    assert not (install / CORE / "bin").exists(), "ament_python scripts belong in lib/<pkg>/, not bin/"

    # The ament index (what `ros2 run`/launch use) finds every package and its share dir.
    code = ("from ament_index_python.packages import get_package_share_directory as g\n"
            f"for p in {PACKAGES!r}: print(g(p))")
    ament_env = {**env, "AMENT_PREFIX_PATH": os.pathsep.join(str(install / p) for p in PACKAGES)}
    proc = subprocess.run([sys.executable, "-c", code], env=ament_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert [Path(s) for s in proc.stdout.split()] == [install / p / "share" / p for p in PACKAGES]


def test_colcon_installed_agno_sim_runs(colcon_install):
    if not (CORE_SRC / "cli.py").exists():
        pytest.skip("agno_msgs_free_pkg/cli.py not written yet")
    install, env = colcon_install
    site = install / CORE / f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"
    run_env = {**env, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    proc = subprocess.run([str(install / CORE / "lib" / CORE / "agno-sim"), "--help"], cwd=install, env=run_env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "--scenario" in proc.stdout


# --------------------------------------------------------------------------- test/conftest.py environment

@pytest.mark.ros
def test_conftest_isolates_ros_and_rclpy_honours_it():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert os.environ["MPLBACKEND"] == "Agg"
    domain = int(os.environ["ROS_DOMAIN_ID"])
    if not os.environ.get("AGNO_TEST_DOMAIN_ID"):
        assert domain == 1 + os.getpid() % 101
    # rclpy started in a child (inheriting os.environ) must land in this session's domain.
    code = ("import rclpy\nrclpy.init()\nnode = rclpy.create_node('agno_env_probe')\n"
            "print(node.context.get_domain_id())\nnode.destroy_node()\nrclpy.shutdown()\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.split()[-1]) == domain
