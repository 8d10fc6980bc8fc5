"""No README number in docs/results is typed by hand (issue 35): every number of every README there
stands in the published data beside it (benchmarks/experiments/readme_numbers.py), every
derived.json is what benchmarks/experiments/derived_numbers.py writes now, and the checker's rules
do what they say on small inputs. No Ray; seconds."""

from __future__ import annotations

import glob
import json
import os

import numpy as np
import pytest

from benchmarks.experiments import derived_numbers as dn
from benchmarks.experiments import readme_numbers as rn

READMES = sorted(os.path.relpath(p, rn.RESULTS)
                 for p in glob.glob(os.path.join(rn.RESULTS, "**", "README.md"), recursive=True))


@pytest.mark.parametrize("readme", READMES)
def test_every_number_of_a_results_readme_stands_in_its_data(readme):
    assert rn.unmatched(os.path.join(rn.RESULTS, readme)) == [], (
        f"docs/results/{readme}: numbers in none of its data files; back them with data or "
        "benchmarks/experiments/derived_numbers.py, or reword (`python -m benchmarks.experiments.readme_numbers`)")


@pytest.mark.parametrize("folder", dn.folders())
def test_every_derived_json_is_what_the_formulas_write_now(folder):
    path = os.path.join(rn.RESULTS, folder, dn.NAME)
    assert os.path.isfile(path), f"run `{dn.COMMAND}`"
    text = open(path).read()
    assert text == dn.render(folder), f"{path} is not what `{dn.COMMAND}` writes now (edited by hand, or stale)"
    data = json.loads(text)
    assert json.dumps(data, indent=1, sort_keys=True) + "\n" == text  # sorted keys, plain JSON
    assert data["reads"] and all(os.path.isfile(os.path.join(rn.RESULTS, folder, r)) for r in data["reads"])


def test_no_derived_json_without_its_formulas():
    written = {os.path.relpath(os.path.dirname(p), rn.RESULTS)
               for p in glob.glob(os.path.join(rn.RESULTS, "**", dn.NAME), recursive=True)}
    assert written <= set(dn.folders())


# ---- the checker's rules, on small inputs --------------------------------------------------------------


def _unmatched(tmp_path, readme: str, **files: str):
    """`readme`'s unmatched numbers in a fresh folder holding `files` (name__ext=text)."""
    folder = tmp_path / f"case{len(list(tmp_path.iterdir()))}"
    folder.mkdir()
    for name, text in files.items():
        (folder / name.replace("__", ".")).write_text(text)
    (folder / "README.md").write_text(readme)
    return rn.unmatched(str(folder / "README.md"))


def _found(text: str, data: str) -> bool:
    (number,) = list(rn.numbers(text))
    return rn.found(number, data, rn.data_values(data))


def test_a_number_is_found_as_written_without_separators_or_rounded_to_its_decimals():
    assert _found("t 1,371 s", '{"t": 1371}') and _found("t 1371 s", "| t | 1,371 s |")
    assert _found("r -56.73", '{"r": -56.7334}') and _found("r -56.7", '{"r": -56.7334}')
    assert not _found("r -56.74", '{"r": -56.7334}')  # rounds elsewhere
    assert _found("r -56.7", '{"r": -56.71}')  # -56.71 prints as -56.7
    assert not _found("beta -214.56", "| beta | -214.6 |")  # more decimals than the data holds
    assert not _found("t 15", '{"t": 150, "u": 1.15}')  # a number is not a part of another
    assert not _found("t 12", "t = 12k")  # 12 is not 12k
    assert _found("lr 6.5e-4", '{"lr": 0.0006466}') and not _found("lr 6.5e-4", '{"lr": 0.0003}')


def test_a_number_found_in_no_data_is_listed_once_in_order(tmp_path):
    out = _unmatched(tmp_path, "a 123.4, b 77, again 123.4, c 5,678 and 42.\n", data__json='{"b": 77}')
    assert out == ["123.4", "5,678", "42"]
    assert _unmatched(tmp_path, "a 123.4\n", data__json='{"a": 123.44}') == []


def test_a_percentage_is_found_as_a_fraction_rounded_to_its_decimals():
    assert _found("coverage 87.3%", '{"coverage": 0.873}') and _found("coverage 96%", '{"c": 0.9612}')
    assert not _found("coverage 87.4%", '{"coverage": 0.873}')
    assert not _found("x 87.3", '{"coverage": 0.873}')  # only a percentage is read as a fraction
    assert [(n.text, n.kind) for n in rn.numbers("BCa covers 85-88%")] == [("85", "percent"), ("88%", "percent")]
    assert _found("17%", '{"x": 17}')  # a percentage the data holds as written


def test_a_magnitude_suffix_and_a_multiple():
    assert _found("native 50k steps", "budget: 50000") and _found("a 7.5k rung", '{"steps": 7500}')
    assert not _found("a 7.5k rung", '{"steps": 7600}')
    assert _found("2.0B rollout steps", '{"rollout": 2021100000}') and not _found("2.1B", '{"r": 2021100000}')
    assert _found("t = 15,000", "t = 15k") and _found("400M", "| 400M |")
    assert not _found("50k", '{"budget": 50}')  # 50k is not 50
    assert _found("3.5x sooner", "| 3.5 |") and not _found("3.6x", "| 3.5 |")


def test_names_and_counts_are_not_looked_up():
    text = ("Run on 2026-12-17 at 01:36 (issue 26, SPEC section 9, session 14) at nice 19 with AVX-512 "
            "kernels: 5 seeds, dims 1-4, box [-1, 1], in 2026.")
    assert list(rn.numbers(text)) == []
    assert [n.text for n in rn.numbers("2000 resamples, 12 seeds, -11.5")] == ["2000", "12", "-11.5"]


def test_data_is_values_not_prose_and_not_this_tools_own_output(tmp_path):
    assert _unmatched(tmp_path, "budget 250 steps\n", config__yaml="# budget 250 (a comment)\nbudget: 300\n") == ["250"]
    assert _unmatched(tmp_path, "budget 300 steps\n", config__yaml="budget: 300\n") == []
    # a CSV's commas part its fields: 64 and 128, never 64,128
    assert _unmatched(tmp_path, "batch 64128\n", t__csv="batch,next\n64,128\n") == ["64128"]
    assert _unmatched(tmp_path, "batch 128\n", t__csv="batch,next\n64,128\n") == []
    # the checker's own output lists README numbers: never data
    assert _unmatched(tmp_path, "x 314.2\n", readme_numbers__json='{"README.md": ["314.2"]}') == ["314.2"]
    # derived.json is data
    assert _unmatched(tmp_path, "x 314.2\n", derived__json='{"values": {"x": 314.159}}') == []


def test_thousands_separators_only_between_digit_groups():
    assert rn.without_separators("1,371 s and 5, 10 and 12,5 and 1,2345") == "1371 s and 5, 10 and 12,5 and 1,2345"
    assert list(rn.data_values("[5, 10], 1,371")) == [5.0, 10.0, 1371.0]


# ---- the derived numbers' reader ----------------------------------------------------------------------


def test_a_report_table_is_read_as_rows(tmp_path):
    (tmp_path / "generated_report.md").write_text(
        "# Report\n\n## Stages\n\n| stage | state | wall time (all runs) |\n|---|---|---|\n"
        "| native-source | done | 1,522 s |\n| search | done | 393 s |\n\n## Threshold\n")
    d = dn.Folder(str(tmp_path))
    assert d.stage_seconds() == {"native-source": 1522.0, "search": 393.0}
    assert dn.minutes(d.stage_seconds(), ["search"]) == {"search_min": 6.55, "rest_min": 1522 / 60,
                                                        "total_min": 1915 / 60, "total_s": 1915.0}
    assert d.reads == ["generated_report.md"]
    assert dn.interval("-354.1 [-444, -237.3]") == (-354.1, -444.0, -237.3)
    np.testing.assert_allclose(dn.number("0.85 of 2"), 0.85)


def test_a_hindsight_folder_derives_its_wall_time_from_summary_json(tmp_path):
    docs = tmp_path / "hindsight_synthetic"
    docs.mkdir()
    (docs / "summary.json").write_text(json.dumps({"stages": {"search": {"wall_s_total": 60.0},
                                                              "target": {"wall_s_total": 30.0}}}))
    (docs / "hindsight.json").write_text("{}")
    assert dn.is_hindsight_run(str(docs))
    written = dn.write(str(docs))
    assert written["values"] == {"wall_s_all_stages": 90.0, "wall_min_all_stages": 1.5}
    assert (docs / dn.NAME).read_text() == dn.render(str(docs))
    assert not dn.is_hindsight_run(str(tmp_path))


def test_plan_costs_table_is_made_from_the_plans_alone(tmp_path):
    """benchmarks.experiments.plan_costs: one row per config, each path's rates and core-hours,
    and the ratio of the expected core-hours, from the published plan files."""
    from benchmarks.experiments import plan_costs

    def plan(kernels, train, hours):
        return {"kernels": kernels, "config": "reacher_tracker4", "throughput": {"train": train, "rollout": 17000.0},
                "total": {"train_upper": 21_000_000, "train_expected": 19_750_000, "rollout_steps": 139_000_000,
                          "trial_starts": 210, "core_hours_upper": hours * 1.1, "core_hours_expected": hours}}
    for k, train, hours in (("mkl", 200.0, 30.0), ("onednn", 300.0, 21.0)):
        (tmp_path / f"reacher_tracker4.{k}.json").write_text(json.dumps(plan(k, train, hours)))
    (tmp_path / "environment.json").write_text(json.dumps({"commit": {"sha": "abcdef0123"},
                                                           "cpu": {"model": "AMD EPYC", "cpus": 2}}))
    text = plan_costs.table(str(tmp_path))
    row = [line for line in text.splitlines() if line.startswith("| reacher_tracker4")]
    assert row == ["| reacher_tracker4 | 200 | 300 | 17,000 | 17,000 | 21M / 20M | 139M | 210 | 33 / 30 | 23 / 21 | 0.70 |"]
    assert "commit abcdef0" in text and (tmp_path / plan_costs.TABLE).read_text() == text
