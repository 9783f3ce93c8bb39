"""examples/notebook.ipynb executes, and its objects show as HTML (nbclient, a real kernel)."""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).parents[1] / "examples" / "notebook.ipynb"


@pytest.mark.slow
def test_example_notebook_executes(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    html = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert len(html) == 3  # the scenario, the run, the comparison
    assert "<table" in html[0]
    assert "SGa" in html[0]
    assert "complete" in html[1] or "degraded" in html[1]
    assert 'src="data:image/png;base64,' in html[1]
    assert "nmpc-central" in html[2]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) == 1  # result.plot(signals=...)
