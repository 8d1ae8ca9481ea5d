"""Figure 2: what it shows, which steps it accepts, and that it needs no GL."""

import imageio.v2 as iio
import numpy as np
import pytest

from dwknn_mj.cli import main
from dwknn_mj.render.figures import default_steps


@pytest.fixture(scope="module")
def run20(tmp_path_factory):
    run = tmp_path_factory.mktemp("fig") / "run"
    assert main(["run", "-n", "10", "-k", "2", "--steps", "20", "--out", str(run), "--quiet"]) == 0
    return run


def test_default_steps_are_the_papers_fractions_of_the_run():
    assert default_steps(2000) == (0, 400, 1200, 2000)
    assert default_steps(20) == (0, 4, 12, 20)
    assert default_steps(1) == (0, 1)  # no step shown twice under two labels


def test_figure2_png_and_pdf_need_no_gl(tmp_path, run20):
    assert main(["figure2", str(run20), str(run20), "--out", str(tmp_path / "fig2"),
                 "--steps-at", "0", "10", "20"]) == 0
    img = iio.imread(tmp_path / "fig2.png")
    assert img.shape[0] > 300 and img.shape[1] > 1000
    assert (tmp_path / "fig2.pdf").read_bytes()[:4] == b"%PDF"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig2.pdf", "fig2.png"]


def test_density_colours_add_a_colour_bar(tmp_path, run20):
    assert main(["figure2", str(run20), "--out", str(tmp_path / "plain")]) == 0
    assert main(["figure2", str(run20), "--out", str(tmp_path / "dens"), "--colour-by",
                 "density"]) == 0
    plain = iio.imread(tmp_path / "plain.png")[..., :3].astype(int)
    dens = iio.imread(tmp_path / "dens.png")[..., :3].astype(int)
    assert dens.shape[1] > plain.shape[1]  # room for the colour bar
    # viridis' yellow end (the bar's top) appears only in the coloured figure.
    yellow = (np.abs(dens - [253, 231, 37]).max(axis=2) < 20).sum()
    assert yellow > 50 and (np.abs(plain - [253, 231, 37]).max(axis=2) < 20).sum() == 0


@pytest.mark.parametrize("steps, bad", [(["0", "21"], "21"), (["-5"], "-5")])
def test_steps_the_run_does_not_have_are_refused(tmp_path, run20, capsys, steps, bad):
    assert main(["figure2", str(run20), "--out", str(tmp_path / "f"), "--steps-at", *steps]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--steps-at {bad} is not a step" in err \
        and "0 .. 20" in err
    assert list(tmp_path.iterdir()) == []


def test_existing_figures_are_kept_unless_overwrite(tmp_path, run20, capsys):
    (tmp_path / "f.png").write_bytes(b"keep")
    assert main(["figure2", str(run20), "--out", str(tmp_path / "f")]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert (tmp_path / "f.png").read_bytes() == b"keep"
    assert main(["figure2", str(run20), "--out", str(tmp_path / "f"), "--overwrite"]) == 0
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["figure2", str(run20), "--out", str(tmp_path / "f"), "--colour-by", "mood",
                 "--overwrite"]) == 2
    assert "'mood'" in capsys.readouterr().err


def test_an_output_that_is_a_directory_is_refused(tmp_path, run20, capsys):
    (tmp_path / "figs").mkdir()
    assert main(["figure2", str(run20), "--out", str(tmp_path / "figs")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is a directory" in err
    assert list(tmp_path.iterdir()) == [tmp_path / "figs"] and not any((tmp_path / "figs").iterdir())
