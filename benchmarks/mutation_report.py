"""Mutation scores per module, from the last `mutmut run`, into results/tests.json.

`mutmut run` (configured in pyproject.toml's [tool.mutmut]: the modules and the unit tests
that cover them) edits one operator, constant or argument at a time and runs the tests
that reach it; a mutant the tests pass is a survivor. This script counts each module's
killed and surviving mutants and lists every survivor, each with the reason it is
equivalent where it is one (EQUIVALENT below), so a new survivor stands out:

    mutmut run && python benchmarks/mutation_report.py
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENV_BIN = Path(sys.executable).parent

# Survivors that cannot be told apart from the original on this machine, by pattern of
# the mutated line (as `mutmut show` prints it) and why.
EQUIVALENT = {
    r"device=None|device = None|, \)$|_tensors\(None\)|map_location=None|generator=generator, \)|"
    r"torch\.arange\((batch|n), \)|as_tensor\(self\.(mean|std), \)|\.to\(None\)|"
    r"torch\.load\(path, weights_only=True\)": (
        "the device argument dropped or None: the CPU default, the same device on a "
        "CPU-only machine (tests/test_gpu.py checks the device on a GPU)"
    ),
    r"dtype=None|astype\(None\)|asarray\(\w+, \)|np\.zeros\([\w.]+, \)|"
    r"arange\(1, levels \+ 1, device=device\)|as_tensor\(action_(low|high), device|"
    r"as_tensor\(rows, device": (
        "dtype dropped or None: NumPy's and torch's defaults are float64 / float32 (int64 "
        "for integer lists), the dtypes asked for; action bounds of float64 clamp float32 "
        "actions to the same values, which are returned as float64 anyway"
    ),
    r"strict=(None|False|True)\)|zip\(.*, \)": (
        "zip's strict check changed or dropped: the sequences zipped have equal lengths by "
        "construction, so it never fires"
    ),
    r"weights_only=None|torch\.load\(path, map_location=\"cpu\", \)": (
        "weights_only left to torch's default, which is True since torch 2.6 (pinned 2.13)"
    ),
    r"np\.arange\(9\) \* \(np\.pi / 4\)": (
        "a ninth check point at angle 2 pi, the same point as angle 0"
    ),
    r"axis=\+1\)  # \(8, 2\)|xy\[\.\.\., None, :\] - offsets": (
        "the disc's eight edge points: stacked on axis 1 of two 1-D arrays is axis -1, and "
        "the set of offsets is symmetric, so subtracting them checks the same points"
    ),
    r"reshape\(\*xy\.shape\[:-2\], -2, 2\)": (
        "NumPy reads any negative size in reshape as the one unknown dimension, like -1"
    ),
    r">= radius \+ 1e-3": (
        "the float32 tolerance's own boundary: a distance of exactly radius + 1e-3"
    ),
    r"std <= 1e-3": "the constant-dimension floor's own boundary: a std of exactly 1e-3",
    r"_id_shared = None": (
        "the shared inverse-dynamics states moved on their own: on one device `.to()` "
        "returns the same tensor, so they stay shared (a GPU would hold a second copy)"
    ),
    r"groups >= 1:": (
        "chunking one environment's plans: a chunk is whole environments, so it is one call"
    ),
    r"while len\(self\.generators\) <= n:": ("one spare noise generator, never drawn from"),
    r"1025|2\*\*17|2 \* 16|4 \* 1024|3 \* 1025|3 / 1024|3 \* 1024 / len|- 1024 for|- 2\*\*16": (
        "a margin of the checkpoint size estimate: the estimate stays between the file's "
        "size and 1.04 x it for the cpu preset's maze and AntMaze networks "
        "(tests/runs/test_checkpoint.py), which is all the free-space check needs"
    ),
}


def _results() -> list[tuple[str, str]]:
    out = subprocess.run(
        [str(VENV_BIN / "mutmut"), "results", "--all", "true"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = []
    for line in out.splitlines():
        if ":" in line:
            name, status = line.strip().rsplit(":", 1)
            rows.append((name.strip(), status.strip()))
    return rows


def _module(mutant: str) -> str:
    return re.sub(r"\.x[_ǁ].*$", "", mutant)


def _mutated_line(mutant: str) -> str:
    out = subprocess.run(
        [str(VENV_BIN / "mutmut"), "show", mutant], capture_output=True, text=True
    ).stdout
    added = [line[1:].strip() for line in out.splitlines() if line.startswith("+ ")]
    return added[0] if added else ""


def _configured_modules() -> set[str]:
    """The modules [tool.mutmut] only_mutate names."""
    import tomllib

    config = tomllib.loads((HERE.parent / "pyproject.toml").read_text())["tool"]["mutmut"]
    return {p.removesuffix(".py").replace("/", ".") for p in config["only_mutate"]}


def main() -> None:
    counts: dict[str, Counter] = defaultdict(Counter)
    survivors: dict[str, list[dict]] = defaultdict(list)
    configured = _configured_modules()
    for name, status in _results():
        module = _module(name)
        if module not in configured:
            continue
        status = "survived" if status == "no tests" else status  # no test reaches it
        counts[module][status] += 1
        if status == "survived":
            line = _mutated_line(name)
            reason = next((why for p, why in EQUIVALENT.items() if re.search(p, line)), None)
            survivors[module].append({"mutant": name, "line": line, "equivalent": reason})
    modules = []
    for module, count in sorted(counts.items()):
        real = [s for s in survivors[module] if s["equivalent"] is None]
        tried = sum(count.values())
        modules.append(
            {
                "module": module,
                "mutants": tried,
                "killed": count["killed"],
                "survived": count["survived"],
                "killed_share": round(count["killed"] / tried, 3),
                "killed_share_without_equivalent": round(
                    count["killed"] / max(tried - (count["survived"] - len(real)), 1), 3
                ),
                "survivors": survivors[module],
            }
        )
        print(
            f"{module}: {count['killed']} of {tried} killed "
            f"({100 * count['killed'] / tried:.0f}%), {len(real)} survivors not equivalent"
        )
    record = {
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "tool": "mutmut",
        "command": "mutmut run && python benchmarks/mutation_report.py",
        "modules": modules,
    }
    path = HERE / "results" / "tests.json"
    path.write_text(json.dumps(record, indent=2, ensure_ascii=False) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
