"""The documents say what the records and the code say, and nothing about how they were made."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "stp"

# Words that narrate how the project was made instead of saying what it does. They are
# spelt in pieces here so that this file passes its own check; pytest's `scope="session"`
# and the like stay allowed: only a numbered or "this" one is caught.
SESSION, ROUND = "sess" + "ion", "rou" + "nd"
PRIVATE_RUNS, PRIVATE_DATA = "runs/" + "ab-", re.escape(".cache/stp/" + "old-")  # private paths
HISTORY = re.compile(
    rf"\b{SESSION}s? \d|\bthis {SESSION}\b|\bsuper"
    r"seded\b|\bearlier (pipeline|rule|default)\b"
    rf"|\bbefore {SESSION}\b|\bwork {ROUND}s?\b|\b{PRIVATE_RUNS}|{PRIVATE_DATA}",
    re.IGNORECASE,
)


def tracked_text_files() -> list[Path]:
    listed = subprocess.run(
        ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=False
    )
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    files = [REPO / name for name in listed.stdout.split("\0") if name]
    keep = (".py", ".md", ".json", ".toml", ".sh", ".txt", ".cfg", ".yaml", ".yml", "")
    return [f for f in files if f.suffix in keep and f.is_file()]


def test_no_file_tells_the_projects_history():
    found = []
    for path in tracked_text_files():
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if HISTORY.search(line):
                found.append(f"{path.relative_to(REPO)}:{number}: {line.strip()[:100]}")
    assert not found, "history words; say what the project does instead:\n" + "\n".join(found)


def test_history_check_catches_a_session_number_but_not_pytest_scopes():
    assert HISTORY.search(f"measured in {SESSION} 12")
    assert HISTORY.search("super" + "seded by the new table")
    assert not HISTORY.search('@pytest.fixture(scope="session")')


def test_readme_and_results_are_what_the_records_generate():
    report = REPO / "benchmarks" / "report.py"
    done = subprocess.run(
        [sys.executable, str(report), "--check"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr


def test_readme_stays_short():
    assert len((REPO / "README.md").read_text().splitlines()) <= 200


def layout_modules() -> set[str]:
    """The modules README's layout block names, as paths under stp/."""
    text = (REPO / "README.md").read_text()
    block = text[text.index("<!-- layout -->") : text.index("<!-- layout end -->")]
    named, folder = set(), ""
    for line in block.splitlines():
        if line.startswith(("tests/", "benchmarks/", "docs/")):
            break
        tokens = line.split()
        if not tokens or not line.startswith("  "):
            continue
        if tokens[0].endswith("/"):
            folder, tokens = tokens[0], tokens[1:]
        elif not line.startswith("   "):
            folder = ""  # a top-level module line
        named |= {folder + t for t in tokens if t.endswith(".py")}
    return named


def test_readme_layout_names_every_module():
    modules = {
        str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if p.name != "__init__.py"
    }
    named = layout_modules()
    assert not modules - named, f"README's layout misses {sorted(modules - named)}"
    assert not named - modules, f"README's layout names missing {sorted(named - modules)}"


def test_readmes_python_example_imports_what_exists():
    text = (REPO / "README.md").read_text()
    code = text[
        text.index("```python") + len("```python") : text.index("```", text.index("```python") + 9)
    ]
    imports = [line for line in code.splitlines() if line.startswith(("from ", "import "))]
    assert imports
    exec("\n".join(imports), {})  # the README's own import lines


def a_record(**fields) -> dict:
    """A results record as benchmarks/sweep.py writes them, `fields` changed."""
    base = dict(task="maze2d-large", variant="stp", protocol="d4rl", score_mean=1.0,
                score_se=None, seeds=3, episodes=50, train_steps=24_000,
                date="2026-12-14", episode_seeds="0..49")  # fmt: skip
    return {**base, **fields}


def test_the_headline_record_is_the_current_rules_at_the_tasks_steps():
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report

    def record(**fields):
        return a_record(**{"starts": "pointmaze", **fields})

    old_rule = record(score_mean=207.0)
    short = record(starts="d4rl", train_steps=6000, score_mean=150.0)
    current = record(starts="d4rl", seeds=1, score_mean=200.0)
    other = record(variant="stp-no-psi", starts="d4rl", score_mean=300.0)
    tuning = record(starts="d4rl", seeds=3, episode_seeds="1000..1049", date="2026-12-15")
    pick = report.headline([old_rule, short, current, other, tuning], "maze2d-large")
    assert pick is current  # reported episode seeds, D4RL's starts, Large's 24k, then seeds
    iql = record(variant="iql", score_mean=50.0, train_steps=20_000)
    assert report.baseline_text(iql, current) == "IQL 50.0 (PointMaze starts)"


def test_a_record_of_another_width_is_no_headline_and_names_its_width():
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report

    default = a_record(starts="d4rl", preset="cpu", width=64, depth=2, score_mean=200.0)
    wide = {**default, "width": 128, "score_mean": 210.0, "date": "2026-12-15"}
    assert report.headline([wide, default], "maze2d-large") is default
    assert report.command(wide, "maze2d").endswith("--variants stp --width 128")
    assert report.command(default, "maze2d").endswith("--variants stp")
    assert (report.sizes(wide), report.sizes(default)) == ("cpu w128", "cpu")
    kitchen = {**default, "task": "kitchen-mixed"}  # the Kitchen widens the cpu preset
    assert (
        report.sizes(kitchen) == "cpu w64" and report.sizes({**kitchen, "width": 128}) == "cpu w128"
    )
    assert report.command(kitchen, "kitchen").endswith("--variants stp --width 64")


def test_the_best_baseline_is_each_algorithms_fullest_record():
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report

    def record(**fields):
        ant = {"task": "antmaze-large-play", "variant": "iql", "env": "d4rl"}
        return a_record(**{**ant, "train_steps": 90_000, "date": "2026-12-23", **fields})

    ours = record(variant="stp", score_mean=94.0)
    hint = record(seeds=1, train_steps=55_000, score_mean=40.0)  # one lucky seed
    iql = record(score_mean=20.0)
    bc = record(variant="bc", score_mean=10.0)
    elsewhere = record(env="gymnasium-robotics", score_mean=60.0)
    tuning = record(episode_seeds="1000..1049", score_mean=70.0, date="2026-12-24")
    pick = report.best_baseline([hint, iql, bc, elsewhere, tuning, ours], ours["task"], ours)
    assert pick is iql
    assert report.best_baseline([elsewhere], ours["task"], ours) is elsewhere  # none alike


def test_a_locomotion_row_notes_its_data_s_behaviour_score():
    sys.path.insert(0, str(REPO / "benchmarks"))
    import report

    hopper = a_record(task="hopper-medium", variant="stp", data_behaviour_score=68.914)
    assert report.note(hopper) == "the data's behaviour 68.9"
    assert report.note(a_record(task="maze2d-umaze", variant="stp")) == ""
