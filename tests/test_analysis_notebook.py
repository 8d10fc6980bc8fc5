"""analysis/salas_results.ipynb runs top to bottom (nbclient, a real Jupyter kernel)."""

import contextlib
import os

import pytest

from tests.helpers import ROOT
from tests.synthetic import make_experiment

nbformat = pytest.importorskip("nbformat", reason="the notebook test needs the test extra (nbformat)")
nbclient = pytest.importorskip("nbclient", reason="the notebook test needs the test extra (nbclient)")

NOTEBOOK = os.path.join(ROOT, "analysis", "salas_results.ipynb")


def _run_notebook(experiment: str, figures: str, monkeypatch):
    """Execute every cell with SALAS_EXPERIMENT set; skip (not fail) when no kernel can start."""
    monkeypatch.setenv("SALAS_EXPERIMENT", experiment)
    monkeypatch.setenv("SALAS_FIGURES", figures)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": os.path.dirname(figures)}})
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(client.setup_kernel())
        except Exception as err:  # noqa: BLE001  (no kernel here: nothing about the notebook is known)
            pytest.skip(f"cannot start a Jupyter kernel: {type(err).__name__}: {err}")
        for index, cell in enumerate(nb.cells):
            client.execute_cell(cell, index)  # raises CellExecutionError with the cell's traceback
    return nb


def _text(nb) -> str:
    parts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            parts.append(out.get("text", ""))
            for kind in ("text/plain", "text/markdown"):
                parts.append(str(out.get("data", {}).get(kind, "")))
    return "\n".join(parts)


def _images(nb) -> int:
    return sum("image/png" in out.get("data", {}) for cell in nb.cells for out in cell.get("outputs", []))


def test_notebook_reads_its_experiment_from_the_environment():
    first = nbformat.read(NOTEBOOK, as_version=4).cells[1].source
    assert 'os.environ.get("SALAS_EXPERIMENT"' in first and "~/salas_results/smoke" in first


def test_notebook_runs_on_a_synthetic_experiment(tmp_path, monkeypatch):
    exp = make_experiment(str(tmp_path / "results"))
    nb = _run_notebook(exp, str(tmp_path / "figures"), monkeypatch)
    text = _text(nb)
    assert f"experiment: {exp}" in text and "k~* = 2" in text
    assert _images(nb) >= 6  # search path, 2 curves, 2 final bars, sweeps
    assert {"search_path.png", "curves_source_median.png", "sweeps.png"} <= set(os.listdir(tmp_path / "figures"))


@pytest.mark.slow
def test_notebook_runs_on_a_half_finished_experiment(tmp_path, monkeypatch):
    exp = make_experiment(str(tmp_path / "results"), stages=("native-source", "random-baseline", "threshold"))
    text = _text(_run_notebook(exp, str(tmp_path / "figures"), monkeypatch))
    assert "not finished (search.json missing)" in text and "target: no evaluations yet" in text
    assert "sweeps: not run yet" in text


@pytest.mark.slow
def test_notebook_runs_on_the_smoke_experiment(smoke_experiment, tmp_path, monkeypatch):
    nb = _run_notebook(smoke_experiment, str(tmp_path / "figures"), monkeypatch)
    assert f"experiment: {smoke_experiment}" in _text(nb)
    assert _images(nb) >= 3
