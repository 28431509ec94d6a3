"""What users see (issue 8): the demo at reduced size end to end, the figures, and the
VTU/PVD series with their arrays."""

import json
import math

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from transit.cli import main  # noqa: E402
from oracle.experiments.indent import IndentProtocol  # noqa: E402
from oracle.units import TransitGroups, transit_to_si  # noqa: E402
from oracle.viz import export, record_run  # noqa: E402

pytestmark = pytest.mark.fe  # runs the FE oracle (the README's test tiers)


def _png_ok(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, path


@pytest.mark.minutes(2.3)
def test_demo_quick_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--quick"]) == 0
    printed = capsys.readouterr().out
    assert str((out / "report.md").resolve()) in printed
    assert "[7/7" in printed  # the progress display went through every stage
    nb = json.loads((out / "report.json").read_text())
    # the numbers the report is about: calibration per level, the loop's verdict, figure data
    assert len(nb["calibration"]["levels"]) == 3
    assert nb["loop"]["misfit"]["flagged"]  # the real residual is found even at reduced size
    stages = nb["loop"]["stages"]
    assert stages and stages[0]["model"] == [] and stages[0]["chi2_dof"] > 2.0
    assert {r["kind"] for r in nb["loop_rows"]} == {"mu_app", "threshold_dP"}
    assert set(stages[0]["scores"]) == set(nb["loop_library"]) and len(nb["loop_library"]) == 3
    assert nb["stores"]["transit_train"] >= 300
    g0 = nb["calibration"]["levels"][0]["G_Pa"]["median"]
    assert 120 < g0 < 260  # Table 1 at 0 M: the paper's 185 Pa within the wide quick-chain band
    fig12 = nb["fig12"]["a5_level1e-06"]
    assert fig12["lo"][0] < fig12["median"][0] < fig12["hi"][0]
    md = (out / "report.md").read_text()
    assert "| stage | model | χ²/dof |" in md and "| row | measured ± σ | role | base | final |" in md
    for png in ("fig5_max", "fig5_return", "fig6", "fig7a", "fig7b", "fig8", "fig9", "fig10", "fig11", "fig12"):
        assert f"({png}.png)" in md
        _png_ok(out / f"{png}.png")
    for png in ("calibration/corner.png", "calibration/predictive.png", "loop/residuals.png"):
        _png_ok(out / png)


def test_transit_series_reads_back_with_its_arrays(tmp_path):
    prm = transit_to_si(TransitGroups(R_star=0.75, a_star=2.19, gamma_star=0.28, G_star=8.0), R_cell=4e-6, mu=30.0,
                        delta_P=40.0)
    res, frames = record_run("transit", params=prm, resolution="coarse", every=4)
    assert res.status == "passed" and len(frames) >= 3
    info = export("transit", frames, tmp_path)
    series = pv.get_reader(info["pvd"])
    assert len(series.time_values) == len(frames)
    assert series.time_values[-1] == pytest.approx(frames[-1].t)
    series.set_active_time_point(len(frames) - 1)
    mesh = series.read()[0]
    assert {"pressure_Pa", "velocity_um_per_s"} <= set(mesh.point_data.keys())
    assert mesh.n_points == len(frames[-1].points)
    # the cell is in µm and its pressures are of the order of ΔP = 40 Pa
    assert 3.0 < mesh.points[:, 1].max() - mesh.points[:, 1].min() < 12.0
    assert 1.0 < np.max(np.abs(mesh.point_data["pressure_Pa"])) < 400.0
    for p in info["png"]:
        _png_ok(__import__("pathlib").Path(p))


def test_cli_indent_vtk_writes_the_fig5_instants(tmp_path, capsys):
    out = tmp_path / "vtk"
    assert main(["oracle", "indent", "--G", "185", "--mu", "30.8", "--gamma", "31", "--resolution", "coarse",
                 "--vtk", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert len(s["vtk"]["png"]) == 2 and s["vtk"]["frames"] > 10
    grid = pv.read(str(out / "indent_0000.vtu"))
    assert "pressure_Pa" in grid.point_data
    assert not any(p.name.startswith(".") for p in out.iterdir())  # nothing half-written left


def test_recorder_frames_are_consistent():
    prot = IndentProtocol(G=185.0, mu=30.8, gamma=31e-6)
    res, frames = record_run("indent", protocol=prot, resolution="coarse", every=10)
    assert res.status == "ok"
    for fr in frames:
        assert fr.pressure.shape == (len(fr.points),) and fr.velocity.shape == (len(fr.points), 2)
        assert fr.triangles.max() < len(fr.points)
    assert math.isclose(frames[0].length_um, 4.0)
