"""Prefect as its users run it, against a real `prefect server` process (one for the module).

- A server named in the user's Prefect profile (PREFECT_HOME/profiles.toml, not the
  environment) gets `mana enrich`'s run: a flow run named for the recipe and the time, tagged,
  task runs named by batch, its logs, artifacts with clip names and a link to the report.
- With no profile and no PREFECT_API_URL, the temporary local API, state in CAT/.prefect, and
  the command says so.
- `mana serve`, then `prefect deploy --name nightly` (prefect.yaml), then stopping serve: the
  yaml's deployment stays scheduled; each schedule has its time zone.
- A nightly run with nothing to do prints a line per recipe, not a row per target.

Subprocesses get an environment without the parent's PREFECT_* (test_pipeline_ops._env) and a
HOME of their own, so no Prefect profile of the machine's user is read.
"""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path

import pytest
from catalogs import BANDAI
from subprocs import MANA, ROOT, WAIT_S, Procs, child_env
from test_pipeline_ops import _api, prefect_server  # noqa: F401 (a fixture)

from catalog.ingest import ingest
from catalog.store import Catalog

PREFECT = shutil.which("prefect", path=str(Path(MANA).parent)) or "prefect"
# Two targets (the normal wave and right-hand raise), one per batch: a quick run that still has batches.
TINY = """
name = "tiny-elderly"
[examples]
a = ["content:walk", "style:normal"]
a_prime = ["content:walk", "style:elderly"]
pair_by = "take"
[targets]
tags = ["style:normal"]
exclude = ["content:walk", "content:run", "content:raise-up-left-hand", "content:walk-turn-left"]
[output]
set_tags = ["style:elderly"]
[engine]
root = "keep"
"""
TARGET_NAMES = {"dataset-2_wave-right-hand_normal_001", "dataset-2_raise-up-right-hand_normal_001"}


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A catalog of the Bandai samples, and the tiny recipe in a folder of its own."""
    root = tmp_path_factory.mktemp("users")
    assert not ingest(Catalog.create(root / "catalog"), [BANDAI], workers=1).failed
    (root / "recipes").mkdir()
    (root / "recipes" / "tiny.toml").write_text(TINY)
    return root


def _user_env(home: Path, **extra: str) -> dict[str, str]:
    """The environment of a user whose HOME is ``home``: Prefect finds its profiles as it would
    for them (PREFECT_HOME, else ~/.prefect)."""
    env = child_env(HOME=str(home), **extra)
    del env["PREFECT_PROFILES_PATH"]
    return env


def _profile_home(tmp: Path, url: str) -> Path:
    """A PREFECT_HOME whose active profile names the server, as `prefect config set` leaves it."""
    home = tmp / "prefect-home"
    home.mkdir()
    (home / "profiles.toml").write_text(f'active = "team"\n\n[profiles.team]\nPREFECT_API_URL = "{url}"\n')
    return home


@pytest.fixture(scope="module")
def served_run(base, prefect_server, tmp_path_factory):  # noqa: F811
    """`mana enrich` with the server in the user's profile: (catalog, JSON summary, stderr, env)."""
    tmp = tmp_path_factory.mktemp("profile")
    cat = tmp / "catalog"
    shutil.copytree(base / "catalog", cat)
    env = _user_env(tmp, PREFECT_HOME=str(_profile_home(tmp, prefect_server)))
    ps = Procs(tmp)
    try:
        args = [MANA, "enrich", "--catalog", cat, "--recipe", base / "recipes" / "tiny.toml", "--batch-size", "1"]
        rc, out, err = ps.run("enrich", [*args, "--format", "json"], env)
    finally:
        ps.close()
    assert rc == 0, err[-3000:]
    return cat, json.loads(out), err, env


def test_enrich_reports_to_the_server_of_the_users_profile(served_run, prefect_server):  # noqa: F811
    cat, summary, err, _ = served_run
    assert f"prefect: server {prefect_server} (profile team)" in err.splitlines()
    assert summary["computed"] == 2 and summary["failed"] == 0
    assert summary["prefect"]["api"] == prefect_server and summary["prefect"]["profile"] == "team"
    record = json.loads((cat / "runs" / f"{summary['run_id']}.json").read_text())
    assert record["prefect"] == summary["prefect"]
    assert not (cat / ".prefect").exists()  # no temporary API was started

    run = _api(prefect_server, f"/flow_runs/{summary['run_id']}")
    assert run["state_type"] == "COMPLETED"
    assert re.fullmatch(r"tiny-elderly \d{4}-\d\d-\d\d \d\d:\d\d", run["name"]), run["name"]
    assert run["name"] == record["run_name"]
    assert {"recipe:tiny-elderly", "catalog:catalog", "enrich"} <= set(run["tags"])
    # The plan `mana enrich` made is handed to the flow in the process; the API stores its id
    # only, not a row per target.
    assert set(run["parameters"]) >= {"catalog", "recipe", "plan_id"} and "plan" not in run["parameters"]
    assert re.fullmatch(r"[0-9a-f]{32}", run["parameters"]["plan_id"]) and len(json.dumps(run["parameters"])) < 1000
    by_run = {"flow_runs": {"id": {"any_": [summary["run_id"]]}}}
    names = sorted(t["name"] for t in _api(prefect_server, "/task_runs/filter", by_run))
    batches = [n for n in names if "batch" in n]
    assert batches == ["analogize batch 1/2 (1 target)", "analogize batch 2/2 (1 target)"], names

    # The flow's logs reached the server (sent in the background: bounded wait).
    deadline = time.monotonic() + 30
    while not (logs := _api(prefect_server, "/logs/filter", {"logs": {"flow_run_id": {"any_": [run["id"]]}}})):
        assert time.monotonic() < deadline, "no log of the flow run reached the server"
        time.sleep(1)
    assert any("tiny-elderly" in entry["message"] for entry in logs)

    arts = _api(prefect_server, "/artifacts/filter", {"artifacts": {"flow_run_id": {"any_": [run["id"]]}}})
    (table,) = [a for a in arts if a["type"] == "table"]
    rows = json.loads(table["data"]) if isinstance(table["data"], str) else table["data"]
    assert {r["name"] for r in rows} == TARGET_NAMES
    assert {r["b_prime"] for r in rows} == set(summary["clips"])
    (link,) = [a for a in arts if a["key"] == "enrich-tiny-elderly-report"]  # Prefect stores links as markdown
    report = Path(record["report"])
    assert report.is_file() and report.parent == cat.resolve() / "reports"
    assert f"({report.resolve().as_uri()})" in link["data"]


def test_without_a_profile_the_temporary_api_is_used_and_named(base, prefect_server, procs, tmp_path):  # noqa: F811
    cat = tmp_path / "catalog"
    shutil.copytree(base / "catalog", cat)
    recipe = tmp_path / "one.toml"  # one target: the wave
    recipe.write_text(
        TINY.replace('"content:walk-turn-left"]', '"content:walk-turn-left", "content:raise-up-right-hand"]')
    )
    env = _user_env(tmp_path)  # no PREFECT_HOME, no ~/.prefect: nothing configured
    rc, out, err = procs.run("enrich", [MANA, "enrich", "--catalog", cat, "--recipe", recipe, "--format", "json"], env)
    assert rc == 0, err[-3000:]
    summary = json.loads(out)
    assert summary["computed"] == 1
    home = cat.resolve() / ".prefect"
    assert f"prefect: temporary local API (state in {home})" in err.splitlines()
    assert summary["prefect"] == {"api": "temporary", "profile": None, "home": str(home)}
    assert (home / "prefect.db").is_file()
    assert not (tmp_path / ".prefect").exists()  # mana left no Prefect home in the user's HOME
    with pytest.raises(OSError, match="404"):  # the server knows nothing of this run
        _api(prefect_server, f"/flow_runs/{summary['run_id']}")


def test_a_profile_naming_a_server_that_is_down_is_one_line(base, procs, tmp_path):  # noqa: F811
    import socket

    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        dead = f"http://127.0.0.1:{sock.getsockname()[1]}/api"
    cat = tmp_path / "catalog"
    shutil.copytree(base / "catalog", cat)
    env = _user_env(tmp_path, PREFECT_HOME=str(_profile_home(tmp_path, dead)))
    args = [MANA, "enrich", "--catalog", cat, "--recipe", base / "recipes" / "tiny.toml"]
    rc, out, err = procs.run("enrich", args, env)
    assert rc == 1 and f"prefect: server {dead} (profile team) does not answer" in err, err[-3000:]
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (cat / "runs").exists() and not (cat / ".prefect").exists()


def test_nightly_with_nothing_to_do_prints_a_line_per_recipe(served_run, base, prefect_server, procs):  # noqa: F811
    cat, summary, _, env = served_run
    args = [MANA, "nightly", "--catalog", cat, "--recipes", base / "recipes", "--runner", "threads"]
    rc, out, err = procs.run("nightly", args, env)
    assert rc == 0, err[-3000:]
    lines = out.strip().splitlines()
    assert lines == [
        "recipe tiny-elderly: 0 computed, 0 from cache, 2 already derived, 0 failed",
        "nightly: 0 computed, 0 failed, 0 broken recipe(s)",
    ], out
    assert not any(c in out for c in summary["clips"])
    # The nightly run's enrich subflow carries the kind of run.
    runs = _api(
        prefect_server, "/flow_runs/filter", {"flow_runs": {"tags": {"all_": ["nightly", "recipe:tiny-elderly"]}}}
    )
    assert runs and all(re.fullmatch(r"tiny-elderly \d{4}-\d\d-\d\d \d\d:\d\d", r["name"]) for r in runs)


def _deployment(url: str, name: str) -> dict | None:
    try:
        return _api(url, f"/deployments/name/nightly/{name}")
    except OSError:
        return None


def test_serve_and_prefect_deploy_do_not_collide(base, prefect_server, procs, tmp_path):  # noqa: F811
    cat = tmp_path / "catalog"
    shutil.copytree(base / "catalog", cat)
    env = _user_env(tmp_path, PREFECT_HOME=str(_profile_home(tmp_path, prefect_server)), MANA_HOME=str(ROOT))
    serve_args = [MANA, "serve", "--catalog", cat, "--recipes", base / "recipes", "--interval", "3600"]
    serve = procs.start("serve", [*serve_args, "--timezone", "Europe/Paris"], env)
    deadline = time.monotonic() + WAIT_S
    while (served := _deployment(prefect_server, "mana-serve")) is None:
        assert serve.poll() is None, f"mana serve exited:\n{procs.output('serve')[1][-3000:]}"
        assert time.monotonic() < deadline, "mana serve registered no deployment within the time limit"
        time.sleep(1)
    assert not served["paused"]
    (sched,) = served["schedules"]
    assert sched["schedule"]["interval"] == 3600.0 and sched["schedule"]["timezone"] == "Europe/Paris"

    # The team's deployment from prefect.yaml, while serve runs.
    try:
        _api(prefect_server, "/work_pools/", {"name": "mana-pool", "type": "process"})
    except OSError as e:
        assert "409" in str(e)  # made by an earlier run of this module on the same server: fine
    rc, _, err = procs.run("deploy", [PREFECT, "--no-prompt", "deploy", "--name", "nightly"], env)
    assert rc == 0, err[-3000:]
    yaml_dep = _deployment(prefect_server, "nightly")
    assert yaml_dep["id"] != served["id"] and yaml_dep["work_pool_name"] == "mana-pool"

    # serve will not take the yaml's deployment over (nor pause it): one line, exit 2.
    rc, _, err = procs.run("serve-nightly", [*serve_args, "--name", "nightly"], env)
    assert rc != 0 and "deployment nightly/nightly exists on work pool mana-pool" in err, err[-3000:]
    assert "Traceback" not in err

    procs.stop(serve)
    assert serve.poll() is not None
    # Stopping serve paused its own deployment only: the yaml's cron still runs, in its zone.
    after = _deployment(prefect_server, "nightly")
    assert not after["paused"] and after["status"] != "DISABLED"
    (cron,) = after["schedules"]
    assert cron["active"] and cron["schedule"]["cron"] == "0 2 * * *" and cron["schedule"]["timezone"] == "UTC"
    assert _deployment(prefect_server, "mana-serve")["paused"]


def test_local_timezone_is_an_iana_name(monkeypatch):
    from zoneinfo import ZoneInfo

    from mana.pipeline_commands import local_timezone

    monkeypatch.setenv("TZ", "Asia/Tokyo")
    assert local_timezone() == "Asia/Tokyo"
    monkeypatch.setenv("TZ", "Not/AZone")
    zone = local_timezone()  # the machine's (/etc/localtime) or UTC, never the bad name
    assert zone != "Not/AZone"
    ZoneInfo(zone)
