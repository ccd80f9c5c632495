"""`dyad inspect PATH [--json]` through the CLI dispatcher."""

import json

import pytest

from dyad.cli import main
from dyad.corpus.testing import make_generic_corpus, make_mini_iemocap


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    return make_mini_iemocap(tmp_path_factory.mktemp("iem") / "IEMOCAP_full_release")


def _json(capsys, *args):
    rc = main(["inspect", *map(str, args), "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    return json.loads(out)


def test_inspect_iemocap_json(mini, capsys):
    s = _json(capsys, mini.root)
    assert s["reader"] == "iemocap" and s["corpus"] == "iemocap"
    assert list(s["sessions"]) == ["Session1", "Session2", "Session5"]
    s1 = s["sessions"]["Session1"]
    assert s1["dialogs"] == 2
    # turns: Ses01F_impro01 has 5 utterances (incl. the XX one), Ses01M_script01_1 has 3
    assert s1["turns"] == 8
    assert s1["speakers"]["Ses01_F"]["audio_hours"] == pytest.approx((8.0 + 6.0) / 3600)
    assert s1["speakers"]["Ses01_M"]["turns"] == 5
    assert s1["speakers"]["Ses01_F"]["speech_hours"] == pytest.approx((1.5 + 1.6 + 1.8) / 3600)
    laugh = s1["events"]["laugh"]
    durations = [0.3, 1.6, 0.4, 0.3, 0.2]  # the five Session1 laughs (see test_iemocap)
    assert laugh["count"] == 5
    assert laugh["rate_per_min"] == pytest.approx(5 / (14.0 / 60))
    assert laugh["duration_s"]["max"] == pytest.approx(1.6)
    import numpy as np

    assert laugh["duration_s"]["mean"] == pytest.approx(np.mean(durations))
    assert laugh["duration_s"]["std"] == pytest.approx(np.std(durations))
    assert laugh["sources"] == {"forced_alignment": 3, "transcription": 2}
    tot = s["total"]
    assert tot["dialogs"] == 4 and tot["events"]["laugh"]["count"] == 8
    assert tot["hours"] == pytest.approx(24.0 / 3600)
    # channel maps with how they were decided
    cm = s["channel_maps"]["Ses01M_script01_1"]
    assert cm["channel_map"] == {"Ses01_F": 1, "Ses01_M": 0}
    assert cm["channel_decision"]["method"] == "energy"
    # everything skipped, with file, line and reason
    n_unmatched = sum(mini.unmatched_lines.values())
    assert s["skipped"]["count"] == n_unmatched + 1
    assert sum(n for k, n in s["skipped"]["by_kind"].items() if "not an utterance line" in k) == n_unmatched
    assert any("no motion capture" in it["reason"] for it in s["skipped"]["items"])
    assert all(it["line"] for it in s["skipped"]["items"] if "utterance" in it["reason"])
    # one entry per dialog
    d = s["dialogs"]["Ses01F_impro01"]
    assert d["speakers"] == ["Ses01_F", "Ses01_M"] and d["turns"] == [2, 3]
    assert d["events"] == [{"laugh": 2}, {"laugh": 2}] and d["head_motion"] == [True, False]


def test_inspect_text_output(mini, capsys):
    rc = main(["inspect", str(mini.root), "--dialogs"])
    out = capsys.readouterr().out
    assert rc == 0
    for needle in ("Session1: 2 dialogs", "Session5: 1 dialog,", "total: 4 dialogs", "channel maps:",
                   "Ses01M_script01_1: Ses01_F->ch1, Ses01_M->ch0  (energy, margin", "skipped: 7",
                   "laugh", "forced_alignment=3, transcription=2", "not an utterance line",
                   "Ses05M_script01_1b  Session5"):
        assert needle in out, needle


def test_inspect_generic_autodetect(tmp_path, capsys):
    spec = make_generic_corpus(tmp_path / "g", stereo=True, annotations="eaf")
    s = _json(capsys, spec.root)
    assert s["reader"] == "generic"
    ev = s["total"]["events"]
    assert {k: v["count"] for k, v in ev.items()} == {"gaze_at_partner": 2, "laugh": 4, "nod": 2, "smile": 4}
    assert s["total"]["events_by_speaker"]["dyad00_B"] == {"gaze_at_partner": 1, "laugh": 1, "smile": 2}
    assert s["channel_maps"]["dyad00"]["channel_map"] == {"dyad00_A": 1, "dyad00_B": 0}
    assert s["skipped"]["count"] == 0 and s["warnings"]["count"] == 0


def test_inspect_reports_skips_and_strict_fails(tmp_path, capsys):
    spec = make_generic_corpus(tmp_path / "g", head=False)
    with open(spec.root / "events.tsv", "a") as f:
        f.write("dyad00\tdyad00_A\tlaugh\t2.0\t1.0\tx\t0.01\n")
        f.write("dyad00\tdyad00_A\tlaugh\t3.0\t9.0\tx\t0.01\n")
    s = _json(capsys, spec.root)
    assert s["skipped"]["count"] == 1 and s["skipped"]["items"][0]["line"] == 10
    assert s["warnings"]["count"] == 1 and "clipped" in s["warnings"]["items"][0]["reason"]
    rc = main(["inspect", str(spec.root), "--strict"])
    err = capsys.readouterr().err
    assert rc == 1 and "events.tsv:10: expected 'end' >= 'start'" in err


def test_inspect_bad_paths(tmp_path, capsys):
    assert main(["inspect", str(tmp_path)]) == 1
    assert "unknown corpus layout" in capsys.readouterr().err
    assert main(["inspect", str(tmp_path / "nope")]) == 1
    assert main(["inspect", str(tmp_path), "--reader", "nosuch"]) == 1
    assert "unknown corpus reader 'nosuch'" in capsys.readouterr().err


@pytest.mark.slow
def test_inspect_console_entry_point(mini):
    """The installed `dyad` command end to end (a fresh interpreter, as a user runs it)."""
    import shutil
    import subprocess
    import sys

    exe = shutil.which("dyad", path=str(__import__("pathlib").Path(sys.executable).parent))
    cmd = [exe] if exe else [sys.executable, "-m", "dyad.cli"]
    out = subprocess.run([*cmd, "inspect", str(mini.root), "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["total"]["dialogs"] == 4 and s["total"]["events"]["laugh"]["count"] == 8
    assert out.stderr == ""  # repairs and skips are in the report, not sprayed on stderr


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["generic", "iemocap"])
def test_inspect_detects_simulated_corpora(tmp_path, capsys, layout):
    writer = pytest.importorskip("dyad.simulate.writer")
    from dyad.simulate.config import SimConfig

    out = writer.simulate_corpus(SimConfig(sessions=1, dialogs_per_session=1, minutes=0.1, seed=1),
                                 tmp_path / "sim", layout=layout, progress=False)
    s = _json(capsys, out)
    assert s["reader"] == "simulated" and s["total"]["dialogs"] == 1
    if layout == "iemocap":  # read by the IEMOCAP reader underneath: the channel map was decided
        (cm,) = s["channel_maps"].values()
        dec = cm["channel_decision"]
        assert dec["method"] == "energy" and dec["margin_db"] > 6
        assert dec["ambiguous"] == (dec["evidence"] != "both")  # 6 s dialogs may lack one actor's solo speech
    assert main(["inspect", str(out), "--strict"]) == 0
    capsys.readouterr()


# ------------------------------------------------------------------ review fixes (A2)
def test_inspect_annotations_and_override(tmp_path, capsys):
    from dyad.corpus.testing import _write_annotation

    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    ann = tmp_path / "ann"
    ann.mkdir()
    (ann / "gaze.tsv").write_text("dialog\tspeaker\ttype\tstart\tend\n"
                                  "Ses01F_impro01\tF\tgaze_at_partner\t1.0\t3.0\n"
                                  "Ses01F_impro01\tM\tgaze_at_partner\t2.0\t2.5\n")
    _write_annotation(ann, "Ses02F_impro02", "textgrid", {"F_smile": [(0.5, 1.0), (2.0, 2.25)]}, 5.0)
    s = _json(capsys, mini.root, "--annotations", ann, "--override", "Ses01M_script01_1=FM", "--override", "Ses02F_impro02=mf")
    ev = s["total"]["events"]
    assert ev["smile"]["count"] == 2 and ev["smile"]["duration_s"]["max"] == pytest.approx(0.5)
    assert ev["smile"]["sources"] == {"textgrid:F_smile": 2}
    assert ev["gaze_at_partner"]["count"] == 2 and ev["gaze_at_partner"]["duration_s"]["mean"] == pytest.approx(1.25)
    cm = s["channel_maps"]
    assert cm["Ses01M_script01_1"]["channel_map"] == {"Ses01_F": 0, "Ses01_M": 1}
    assert cm["Ses01M_script01_1"]["channel_decision"]["method"] == "config"
    assert cm["Ses02F_impro02"]["channel_map"] == {"Ses02_F": 1, "Ses02_M": 0}
    assert cm["Ses01F_impro01"]["channel_decision"]["method"] == "energy"
    rc = main(["inspect", str(mini.root), "--override", "Ses01M_script01_1=FM"])
    assert rc == 0 and "Ses01M_script01_1: Ses01_F->ch0, Ses01_M->ch1  (config)" in capsys.readouterr().out


def test_inspect_option_errors(tmp_path, capsys):
    spec = make_generic_corpus(tmp_path / "g", n_dialogs=1, head=False)
    with pytest.raises(SystemExit) as exc:
        main(["inspect", str(spec.root), "--override", "dyad00=LR"])
    assert exc.value.code == 2 and "expected DIALOG=FM or DIALOG=MF, got 'dyad00=LR'" in capsys.readouterr().err
    assert main(["inspect", str(spec.root), "--override", "dyad00=FM"]) == 1
    assert "--override sets IEMOCAP channel maps" in capsys.readouterr().err
    assert main(["inspect", str(spec.root), "--annotations", str(tmp_path / "nowhere")]) == 1
    assert "nowhere: annotation folder not found" in capsys.readouterr().err


def test_dyad_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    listed = [ln.split()[0] for ln in out.split("commands:")[1].splitlines() if ln.startswith("  ") and not ln.startswith("   ")]
    assert listed == ["run", "simulate", "inspect", "report"]
    assert main([]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and "usage: dyad <command>" in cap.err
    assert main(["nosuch"]) == 2 and "unknown command 'nosuch'" in capsys.readouterr().err


def test_package_ships_the_config_tree():
    """What a wheel must contain for `pkg://dyad.conf` to work wherever dyad is installed."""
    from importlib.resources import files

    conf = files("dyad.conf")
    assert conf.joinpath("run.yaml").is_file() and conf.joinpath("simulate.yaml").is_file()
    corpus = {p.name for p in conf.joinpath("corpus").iterdir() if p.name.endswith(".yaml")}
    assert {"generic.yaml", "iemocap.yaml", "simulated.yaml"} <= corpus


@pytest.mark.slow
def test_wheel_ships_conf_yaml(tmp_path):
    """Build the wheel (no network, no isolation) and look inside it."""
    import subprocess
    import sys
    import zipfile
    from pathlib import Path

    import dyad

    import shutil

    root = Path(dyad.__file__).resolve().parent.parent
    if not (root / "pyproject.toml").is_file():
        pytest.skip("not a source checkout")
    # build from a copy: an in-tree build would leave build/ and egg-info behind in the checkout
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "dist")
    for name in ("dyad", "algorithms", "evaluation", "conf"):
        shutil.copytree(root / name, src / name, symlinks=True, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(root / name, src / name)
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("dyad-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ("dyad/conf/__init__.py", "dyad/conf/run.yaml", "dyad/conf/corpus/iemocap.yaml",
                   "dyad/conf/corpus/generic.yaml", "dyad/conf/corpus/simulated.yaml"):
        assert needed in names, needed
