"""Packaging (issue 22, item 5): ``doremi_bt.__version__``, the main names at the package's top,
and every third-party package the source imports declared in pyproject.toml."""

import ast
import importlib.metadata
import re
import sys
import tomllib
from pathlib import Path

import doremi_bt

ROOT = Path(__file__).parent.parent
PACKAGES = ("doremi_bt", "robots", "skills", "trees")
# Import names that no installed distribution maps to: the distribution that provides them.
KNOWN_DISTRIBUTIONS = {"pinocchio": "pin"}
# Names that are no distribution (typing-only stubs).
NOT_DISTRIBUTIONS = {"_typeshed"}


def pyproject():
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def requirement_name(requirement: str) -> str:
    name = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement.strip()).group(0)
    return re.sub(r"[-_.]+", "-", name).lower()


def declared() -> set[str]:
    project = pyproject()["project"]
    names = {requirement_name(r) for r in project["dependencies"]}
    for extra in project["optional-dependencies"].values():
        names |= {requirement_name(r) for r in extra}
    return names


def third_party_imports() -> dict[str, set[str]]:
    """Top-level import name -> files that import it, for every non-stdlib, non-project import."""
    found: dict[str, set[str]] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if (
                        top not in sys.stdlib_module_names
                        and top not in PACKAGES
                        and top not in NOT_DISTRIBUTIONS
                    ):
                        found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def test_version_is_the_installed_distributions():
    assert doremi_bt.__version__ == importlib.metadata.version("doremi-bt")
    assert doremi_bt.__version__ == pyproject()["project"]["version"]


def test_main_names_are_importable_from_the_package():
    from doremi_bt import (  # noqa: F401
        Detector,
        Episode,
        EpisodeLimits,
        Planner,
        RunContext,
        RunSpec,
        ScriptedPlanner,
        SkillLeaf,
        SkillRegistry,
        World,
        run,
    )
    from doremi_bt.runner import run as runner_run

    assert run is runner_run
    for name in doremi_bt.__all__:
        assert getattr(doremi_bt, name) is not None
    assert set(doremi_bt.__all__) <= set(dir(doremi_bt))


def test_every_third_party_import_is_declared():
    mapping = importlib.metadata.packages_distributions()
    names = declared()
    missing = {}
    for module, files in third_party_imports().items():
        distributions = mapping.get(module) or [KNOWN_DISTRIBUTIONS.get(module, module)]
        if not {requirement_name(d) for d in distributions} & names:
            missing[module] = sorted(files)
    assert not missing, f"imported but not declared in pyproject.toml: {missing}"


def test_dev_takes_every_extra_so_setup_sh_installs_what_the_readme_needs():
    extras = pyproject()["project"]["optional-dependencies"]
    assert {"vlm", "llm", "ray"} <= set(extras)
    (self_reference,) = [r for r in extras["dev"] if requirement_name(r) == "doremi-bt"]
    taken = set(re.search(r"\[(.*)\]", self_reference).group(1).split(","))
    assert set(extras) - {"dev", "all"} <= taken
    assert "'.[dev]'" in (ROOT / "setup.sh").read_text(encoding="utf-8")
