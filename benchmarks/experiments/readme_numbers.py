"""Which numbers in docs/results READMEs are not in the published data beside them (issue 35).

    python -m benchmarks.experiments.readme_numbers [--out docs/results/readme_numbers.md]

A README number can drift from its data only where a person typed it. This lists, per README
under docs/results, each number of its prose and tables that appears in none of the data files
it can be checked against: the files of its own folder (generated_report.md, *.json, *.csv,
generated *.md tables, config.yaml, derived.json) and of every docs/results folder or file it
links to. This tool's own output (readme_numbers.md and .json) is never data.

A number counts as found when the data holds it as written (a whole number there, not the start
of a longer one: 15 is not in 150 or 15.4), or with its thousands separators dropped, or as some
data value rounded to its printed digits (-56.73 is found in -56.7334, 6.5e-4 in 6.466e-4). The
data is a YAML file's values (its comments are prose), a CSV file's fields (its commas part them)
and any other file's text. The forms it reads:

- a percentage (`87.3%`, and both ends of a range `85-88%`) is also found where some data value
  x has 100 x rounding to it (87.3% in 0.873);
- a number with a magnitude suffix (`15k`, `7.5k`, `400M`, `2.0B`) stands for 15,000, 7,500,
  400,000,000, 2,000,000,000, rounded at its printed decimals of that unit (2.0B in 2.021e9); a
  data file's own `15k` is the value 15,000 too;
- a multiple (`3.5x`) is the number 3.5.

Not numbers of a result, so not looked up: the integers -10 to 10 written without a suffix
(counts, ranks, dims, the unit box's -1), years 2010-2029 written as four digits, the parts of
an ISO date (2026-12-17) or a clock time (01:36), the number of an issue, a section or a session
(`issue 26`, `SPEC section 9`, `session 14`), a nice level (`nice 19`), and a number joined to a
word by a hyphen (AVX-512).

Derived numbers (a ratio of two data numbers, a sum) stand in the data once
`benchmarks/experiments/derived_numbers.py` writes them, as code over the data, into derived.json.
What it cannot tell: a number that happens to occur elsewhere in the data is counted as found.
So the list is where to look, and a README with none left is one whose numbers all stand in its
data.
"""

from __future__ import annotations

import argparse
import glob
import gzip
import json
import os
import re
import sys
from dataclasses import dataclass
from typing import Dict, Iterator, List, Set, Tuple

import numpy as np
import yaml

from benchmarks.common import REPO, add_out_option, write_table

RESULTS = os.path.join(REPO, "docs", "results")
COMMAND = "python -m benchmarks.experiments.readme_numbers --out docs/results/readme_numbers.md"
#: A number as printed: sign, digits with thousands separators, decimals, exponent, and an optional
#: magnitude suffix (k, M, B), percent sign or multiple sign (x) right after it.
NUMBER = re.compile(r"(?<![\w.])([-+]?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?)([kMB%x]?)(?![\w])")
LINK = re.compile(r"\]\(([^)#\s]+)")
DATA = ("*.json", "*.csv", "*.csv.gz", "*.yaml", "generated_report.md", "*_table.md", "comparison.md",
        "why_k1_runs.md", "selection_rules_table.md")
#: This tool's own output lists README numbers: reading it as data would find each of them.
OWN_OUTPUT = ("readme_numbers.md", "readme_numbers.json")
#: Numbers no data holds because they name or count things, not results: -10 to 10, years.
TRIVIAL = re.compile(r"^(?:-?(?:[0-9]|10)|20[12]\d)$")
#: Spans whose digits are names, not values: ISO dates, clock times, an issue's / section's /
#: session's number, a process's nice level, a number hyphen-joined to a word (AVX-512).
NAMES = re.compile(r"\b\d{4}-\d{2}-\d{2}\b|\b\d{1,2}:\d{2}(?::\d{2})?\b"
                   r"|\b(?:[Ii]ssues?|[Ss]ections?|[Ss]essions?|nice) #?\d+\b|(?<=[A-Za-z]-)\d+\b")
SCALE = {"k": 1e3, "M": 1e6, "B": 1e9}
#: A comma between digits with three digits after it: a thousands separator.
THOUSANDS = re.compile(r"(?<=\d),(?=\d{3}(?!\d))")
#: A percentage range's left end: `85` in `85-88%`.
PERCENT_RANGE = re.compile(r"[-\u2013]\d[\d,]*(?:\.\d+)?%")


@dataclass(frozen=True)
class Number:
    """One number as printed in a README."""

    text: str  # as written, suffix included: "15k", "87.3%", "-56.73"
    digits: str  # without thousands separators, suffix or leading plus: "15", "87.3", "-56.73"
    kind: str  # "plain", "percent" or "scaled" (k, M, B)
    scale: float = 1.0

    @property
    def half_unit(self) -> float:
        """Half the unit of its last printed digit: how far a value may lie from it and print so
        (0.005 for -56.73, 50 for 7.5k, 5e-6 for 6.5e-4)."""
        mantissa, _, exponent = self.digits.lower().partition("e")
        decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
        return 0.5 * 10.0 ** (int(exponent or 0) - decimals) * self.scale

    @property
    def value(self) -> float:
        return float(self.digits) * self.scale


def _text(path: str) -> str:
    if path.endswith(".gz"):
        with gzip.open(path, "rt") as f:
            return f.read()
    with open(path, errors="replace") as f:
        return f.read()


def data_text(path: str) -> str:
    """What a data file holds, as text: a YAML file's values (its comments are prose, typed by hand),
    a CSV file's fields apart (its commas are no thousands separators), any other file as it is."""
    text = _text(path)
    if path.endswith((".yaml", ".yml")):
        return json.dumps(yaml.safe_load(text))
    if path.endswith((".csv", ".csv.gz")):
        return text.replace(",", " , ")
    return text


def without_separators(text: str) -> str:
    """`text` with the thousands separators of its numbers dropped (1,371 -> 1371; 5, 10 stays)."""
    return THOUSANDS.sub("", text)


def numbers(text: str) -> Iterator[Number]:
    """The numbers of `text` that could be results, in order (names and trivial counts left out)."""
    names = [m.span() for m in NAMES.finditer(text)]
    for m in NUMBER.finditer(text):
        if any(a <= m.start() < b for a, b in names):
            continue
        raw, suffix = m.group(1).rstrip(","), m.group(2)  # "5, 10": the comma ends the phrase
        digits = raw.replace(",", "").lstrip("+")
        if suffix == "%" or (not suffix and PERCENT_RANGE.match(text, m.end())):
            yield Number(raw + "%" if suffix else raw, digits, "percent")
        elif suffix in SCALE:
            yield Number(raw + suffix, digits, "scaled", SCALE[suffix])
        elif not TRIVIAL.match(digits):
            yield Number(raw + suffix, digits, "plain")


def data_values(text: str) -> np.ndarray:
    """Every number a data text holds, as floats (a data file's `15k` is 15,000)."""
    out = []
    for m in NUMBER.finditer(without_separators(text)):
        digits = m.group(1).rstrip(",").replace(",", "").lstrip("+")
        try:
            out.append(float(digits) * SCALE.get(m.group(2), 1.0))
        except ValueError:
            pass
    return np.array(out or [np.nan])


def data_files(readme: str) -> List[str]:
    """The data a README can be checked against: its folder's, and that of what it links to."""
    folders = {os.path.dirname(readme)}
    files: Set[str] = set()
    for target in LINK.findall(_text(readme)):
        path = os.path.normpath(os.path.join(os.path.dirname(readme), target))
        if path.startswith(RESULTS) or path.startswith(os.path.join(REPO, "tune_configs")):
            if os.path.isdir(path):
                folders.add(path)
            elif os.path.isfile(path) and not path.endswith(("README.md", ".png")):
                files.add(path)
            if os.path.isfile(path) and path.endswith("README.md"):
                folders.add(os.path.dirname(path))
    for folder in folders:
        for pattern in DATA:
            files.update(glob.glob(os.path.join(folder, pattern)))
    return sorted(p for p in files if os.path.basename(p) not in OWN_OUTPUT)


def _rounds_to(number: Number, values: np.ndarray, factor: float = 1.0) -> bool:
    """Whether some data value (times `factor`) prints as `number` at its decimals."""
    return bool(np.any(np.abs(values * factor - number.value) <= number.half_unit * (1 + 1e-9)))


def found(number: Number, haystack: str, values: np.ndarray) -> bool:
    """Whether `number` stands in the data: as written, without separators, or as a rounded value
    (for a percentage also as a rounded fraction)."""
    plain = without_separators(haystack)
    forms = {number.text, number.text.replace(",", "").lstrip("+")}  # "15k" as written: "15" is not it
    if number.kind == "percent":
        forms |= {number.text.rstrip("%"), number.digits}  # 17% where the data prints 17
    for form in forms:
        pattern = rf"(?<![\d.]){re.escape(form)}(?!\d|\.\d|[kMB]\b)"
        if re.search(pattern, haystack) or re.search(pattern, plain):
            return True
    if _rounds_to(number, values):
        return True
    return number.kind == "percent" and _rounds_to(number, values, 100.0)


def unmatched(readme: str) -> List[str]:
    """The numbers of `readme` found in none of its data files, in order, each once."""
    haystack = "\n".join(data_text(p) for p in data_files(readme))
    values = data_values(haystack)
    out: Dict[str, None] = {}
    for number in numbers(_text(readme)):
        if number.text not in out and not found(number, haystack, values):
            out[number.text] = None
    return list(out)


def table() -> Tuple[str, Dict[str, List[str]]]:
    readmes = sorted(glob.glob(os.path.join(RESULTS, "**", "README.md"), recursive=True))
    result = {os.path.relpath(r, RESULTS): unmatched(r) for r in readmes}
    lines = [f"Generated by `{COMMAND}`: per README, the numbers found in none of its data files.", "",
             "| README | numbers not in its data | first of them |", "|---|---|---|"]
    for name, found_not in result.items():
        lines.append(f"| {name} | {len(found_not)} | {', '.join(found_not[:12])} |")
    return "\n".join(lines) + "\n", result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_out_option(parser)
    args = parser.parse_args(argv)
    text, data = table()
    print(text)
    write_table(args.out, text, data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
