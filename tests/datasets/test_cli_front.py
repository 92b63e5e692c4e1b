"""The root command: --version, the error prefix named once, a missing extra named in one line,
and a real import bug not hidden behind it."""

import importlib.metadata
import subprocess
import sys

import pytest

import landsafe.datasets.dataset_cli as dataset_cli
import landsafe.datasets.extras as extras
from landsafe.datasets.cli import main


def _run(*args, code=None):
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m",
                                                      "landsafe.datasets.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def test_no_arguments_names_the_problem_once():
    res = _run()
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr == ("landsafe: error: the following arguments are required: COMMAND "
                          "(see landsafe --help)\n")


@pytest.mark.parametrize("argv, line", [
    (["dataset", "build", "small", "--workers", "x"],
     "landsafe: error: dataset build: argument --workers: 'x' is not an integer "
     "(see landsafe dataset build --help)"),
    (["dataset"], "landsafe: error: dataset: the following arguments are required: ACTION "
     "(see landsafe dataset --help)"),
    (["render", "frame", "--out", "x"], "landsafe: error: render frame: the following "
     "arguments are required: --altitude (see landsafe render frame --help)"),
])
def test_a_subcommand_error_names_the_subcommand_once(capsys, argv, line):
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err == line + "\n"
    assert err.count("landsafe") == 2  # the prefix and the help hint, no doubled prefix


def test_version_from_package_metadata_without_importing_the_renderer():
    code = ("import sys\nfrom landsafe.datasets.cli import main\n"
            "try:\n    main(['--version'])\nexcept SystemExit as e:\n    rc = e.code\n"
            "print('rc', rc, sorted(m for m in ('mitsuba', 'drjit') if m in sys.modules))")
    res = _run(code=code)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines == [f"landsafe {importlib.metadata.version('landsafe')}",
                     f"mitsuba {importlib.metadata.version('mitsuba')}",
                     f"drjit {importlib.metadata.version('drjit')}",
                     "rc 0 []"]
    assert _run("--version").stdout.splitlines() == lines[:3]


def test_each_optional_module_maps_to_the_extra_that_brings_it():
    # the modules of pyproject's extras (distribution names differ: scikit-image = skimage)
    assert {m: extras.extra_of(m) for m in ("mitsuba", "drjit.auto", "scipy.ndimage",
                                            "sklearn", "skimage", "dask", "distributed",
                                            "bokeh", "torch", "trimesh")} == {
        "mitsuba": "render", "drjit.auto": "render", "scipy.ndimage": "fusion",
        "sklearn": "fusion", "skimage": "fusion", "dask": "cluster",
        "distributed": "cluster", "bokeh": "cluster", "torch": "ml", "trimesh": "render"}
    assert extras.extra_of("numpy") is extras.extra_of("landsafe.render") is None


_INSTALLED = extras.installed


def _missing(monkeypatch, *names):
    """As if the modules ``names`` were not installed."""
    monkeypatch.setattr(extras, "installed",
                        lambda m: m.split(".")[0] not in names and _INSTALLED(m))


def test_a_missing_optional_module_is_one_line_naming_the_extra(monkeypatch, capsys):
    _missing(monkeypatch, "scipy")

    def needs_scipy(args):
        raise ModuleNotFoundError("No module named 'scipy'", name="scipy")

    monkeypatch.setattr(dataset_cli, "_info", needs_scipy)
    assert main(["dataset", "info", "somewhere"]) == 2
    assert capsys.readouterr().err == ("landsafe: error: dataset info needs the fusion extra: "
                                       "pip install 'landsafe[fusion]'\n")
    # a command that declares [render] names it (it includes [fusion])
    import landsafe.datasets.render_cli as render_cli

    monkeypatch.setattr(render_cli, "_cmd_frame", needs_scipy)
    assert main(["render", "frame", "--altitude", "500", "--out", "x"]) == 2
    assert capsys.readouterr().err == ("landsafe: error: render frame needs the render extra: "
                                       "pip install 'landsafe[render]'\n")


def test_a_build_checks_the_render_extra_before_any_work(monkeypatch, capsys, tmp_path):
    _missing(monkeypatch, "mitsuba")
    assert main(["dataset", "build", "small", "--out", str(tmp_path / "d"), "--quiet"]) == 2
    assert capsys.readouterr().err == ("landsafe: error: dataset build needs the render extra: "
                                       "pip install 'landsafe[render]'\n")
    assert not (tmp_path / "d").exists()
    _missing(monkeypatch, "distributed")
    assert main(["dataset", "build", "small", "--scheduler", "tcp://127.0.0.1:1",
                 "--out", str(tmp_path / "d"), "--quiet"]) == 2
    assert "dataset build --scheduler needs the cluster extra: pip install 'landsafe[cluster]'" \
        in capsys.readouterr().err


@pytest.mark.parametrize("name", ["landsafe.datasets.no_such_module", "scipy.no_such_module",
                                  "no_such_package"])
def test_a_real_import_bug_is_not_hidden(monkeypatch, name):
    # a typo in our own imports, a missing submodule of an installed package, or a module
    # that is no extra's: the traceback stays
    def broken(args):
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    monkeypatch.setattr(dataset_cli, "_info", broken)
    with pytest.raises(ModuleNotFoundError):
        main(["dataset", "info", "somewhere"])


def test_the_land_command_offers_the_landing_scores():
    from landsafe.datasets.evaluation.landing import LANDING_SCORES
    from landsafe.fusion.names import SCORES

    assert tuple(SCORES) == tuple(LANDING_SCORES)  # the CLI's choices, without importing landing
