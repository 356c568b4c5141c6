"""torch is an extra, not a base dependency (issue 22, item 5): without it the package, the symbolic
world and the arm run, and the humanoid and the VLM say in one line which extra to install."""

import ast
import json
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).parent.parent
HEAVY = ("torch", "transformers", "tokenizers", "safetensors", "peft", "sentence_transformers")
# The modules that may import torch at their top, each a torch.nn.Module imported only where torch is
# needed: the humanoid's policy (loaded when one is built), the colour-word network (training only)
# and the vision tower's salient-patch embeddings (a model that keeps them, loaded or built).
TORCH_AT_TOP = {"robots/torch_policy.py", "doremi_bt/vlm/colour_words.py", "doremi_bt/vlm/salient_patches.py"}

# Run in a fresh interpreter where importing torch (or transformers) fails as if not installed.
WITHOUT_TORCH = """
import importlib.abc, json, sys

class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "transformers"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NotInstalled())
import doremi_bt
from doremi_bt.errors import DoremiError
from doremi_bt.runner import RunSpec, run

results = {}
for task in ("symbolic-stack", "stack", "move-box", "prepare-food", "obstacle-avoidance"):
    try:
        results[task] = {"success": run(RunSpec(task=task, seed=0)).success}
    except DoremiError as error:
        results[task] = {"error": type(error).__name__, "message": str(error)}
results["torch imported"] = "torch" in sys.modules
print(json.dumps(results))
"""

CLI_WITHOUT_TORCH = """
import importlib.abc, sys

class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "torch":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NotInstalled())
from doremi_bt.cli import main
sys.exit(main(sys.argv[1:]))
"""


def run_python(code, *args, cwd):
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_without_torch_the_arm_runs_and_the_humanoid_names_its_extra(tmp_path):
    done = run_python(WITHOUT_TORCH, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout.strip().splitlines()[-1])
    assert results["symbolic-stack"] == {"success": True}
    assert results["stack"] == {"success": True}
    for task in ("move-box", "prepare-food", "obstacle-avoidance"):
        assert results[task]["error"] == "ConfigError", results[task]
        assert "pip install 'doremi-bt[humanoid]'" in results[task]["message"]
        assert "\n" not in results[task]["message"]
    assert results["torch imported"] is False


def test_the_cli_says_in_one_line_which_extra_a_task_or_detector_needs(tmp_path):
    for argv, extra in (
        (["run", "move-box", "--seed", "0", "--no-images"], "humanoid"),
        (["run", "stack", "--seed", "0", "--no-images", "--detector", "vlm"], "vlm"),
    ):
        done = run_python(CLI_WITHOUT_TORCH, *argv, "--dump-dir", str(tmp_path / argv[1]), cwd=tmp_path)
        assert done.returncode == 2, done.stderr
        errors = [line for line in done.stderr.splitlines() if line.startswith("doremi-bt: error:")]
        assert len(errors) == 1, done.stderr
        assert f"pip install 'doremi-bt[{extra}]'" in errors[0]
        assert "Traceback" not in done.stderr


def test_torch_is_an_extra_that_dev_and_all_include():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert not [r for r in project["dependencies"] if r.startswith("torch")]
    extras = project["optional-dependencies"]
    assert any(r.startswith("torch==") for r in extras["humanoid"])
    assert any(r.startswith("torch==") for r in extras["vlm"])
    for bundle in ("all", "dev"):
        (meta,) = [r for r in extras[bundle] if r.startswith("doremi-bt[")]
        assert {"humanoid", "vlm", "llm", "ray"} <= set(meta[len("doremi-bt[") : -1].split(","))


def test_no_module_but_the_humanoid_policy_imports_a_model_library_at_its_top():
    found = set()
    for package in ("doremi_bt", "robots", "skills", "trees"):
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.parse(path.read_text(encoding="utf-8")).body:  # top-level statements only
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                if any(name.split(".")[0] in HEAVY for name in names):
                    found.add(str(path.relative_to(ROOT)))
    assert found == TORCH_AT_TOP
