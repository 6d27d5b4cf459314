"""Prefect as its users run it, against a real `prefect server` process (one for the session, conftest.py).

- A server named in the user's Prefect profile (PREFECT_HOME/profiles.toml, not the
  environment) gets `mana enrich`'s run: a flow run named for the recipe and the time, tagged,
  task runs named by batch, its logs, artifacts with clip names and a link to the report.
- With no profile and no PREFECT_API_URL, the temporary local API, state in CAT/.prefect, and
  the command says so; a new catalog's database is a copy of the user's migrated template
  (XDG_CACHE_HOME/mana), which a first run makes and a damaged one does not stop.
- `mana serve`, then `prefect deploy --name nightly` (prefect.yaml), then stopping serve: the
  yaml's deployment stays scheduled; each schedule has its time zone.
- A nightly run with nothing to do prints a line per recipe, not a row per target.
- Runs' states tell the truth: failed targets fail the enrich run (its message names them) and
  the nightly (naming the recipe), a warned target leaves a Completed run saying how many; an
  ERROR or WARNING log line per such target, by name; artifact keys name the catalog; the
  nightly's per-recipe task runs are named for their recipe.

Subprocesses get an environment without the parent's PREFECT_* (test_pipeline_ops._env) and a
HOME of their own, so no Prefect profile of the machine's user is read.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from catalogs import BANDAI
from subprocs import MANA, ROOT, WAIT_S, Procs, child_env
from test_pipeline_ops import _api

from catalog.ingest import ingest
from catalog.query import query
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
WAVE = "dataset-2_wave-right-hand_normal_001"
# One target, the wave, whose skeleton has no joint of that name: the target fails.
BAD_FEET = (
    TINY.replace('name = "tiny-elderly"', 'name = "bad-feet"').replace(
        '"content:walk-turn-left"]', '"content:walk-turn-left", "content:raise-up-right-hand"]'
    )
    + 'feet = [["NoSuchAnkle"], ["Foot_R"]]\n'
)
# The wave again from two example pairs, the run's left out for its length ratio (3.49 > 3):
# B' is made, with a warning ("example pair left out"). PAIRS: the pairs' clip ids.
WARNED = """
name = "warned"
[examples]
pairs = PAIRS
[targets]
tags = ["content:wave-right-hand", "style:normal"]
[output]
set_tags = ["style:elderly"]
[engine]
root = "keep"
max_length_ratio = 3.0
"""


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
def served_run(base, prefect_server, tmp_path_factory):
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


def test_enrich_reports_to_the_server_of_the_users_profile(served_run, prefect_server):
    cat, summary, err, _ = served_run
    assert f"prefect: server {prefect_server} (profile team)" in err.splitlines()
    assert summary["computed"] == 2 and summary["failed"] == 0
    assert summary["prefect"]["api"] == prefect_server and summary["prefect"]["profile"] == "team"
    record = json.loads((cat / "runs" / f"{summary['run_id']}.json").read_text())
    assert record["prefect"] == summary["prefect"]
    assert not (cat / ".prefect").exists()  # no temporary API was started

    run = _api(prefect_server, f"/flow_runs/{summary['run_id']}")
    assert run["state_type"] == "COMPLETED"
    assert run["state"]["message"] == "2 computed, 0 from cache, 0 already derived"  # and no warning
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
    # Keys name the recipe and the catalog: its folder and a hash of its path.
    key = f"enrich-tiny-elderly-catalog-{hashlib.sha256(str(cat.resolve()).encode()).hexdigest()[:8]}"
    assert {a["key"] for a in arts if a["key"]} == {key, key + "-report", key + "-summary"}
    (link,) = [a for a in arts if a["key"] == key + "-report"]  # Prefect stores links as markdown
    report = Path(record["report"])
    assert report.is_file() and report.name == "index.html" and report.parent.parent == cat.resolve() / "reports"
    assert f"({report.resolve().as_uri()})" in link["data"]


def test_without_a_profile_the_temporary_api_is_used_and_named(base, prefect_server, procs, tmp_path):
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


def _one_target_run(base: Path, tmp: Path, name: str, cache: Path, procs) -> Path:
    """`mana enrich` of the wave on a new copy of the catalog, nothing configured, with ``cache``
    as the user's cache; the catalog."""
    cat = tmp / name
    shutil.copytree(base / "catalog", cat)
    recipe = tmp / "one.toml"
    recipe.write_text(
        TINY.replace('"content:walk-turn-left"]', '"content:walk-turn-left", "content:raise-up-right-hand"]')
    )
    env = _user_env(tmp, XDG_CACHE_HOME=str(cache))
    args = [MANA, "enrich", "--catalog", cat, "--recipe", recipe, "--format", "json"]
    rc, out, err = procs.run(name, args, env)
    assert rc == 0, err[-3000:]
    assert json.loads(out)["computed"] == 1
    return cat


def _revision(db: Path) -> str:
    import sqlite3

    con = sqlite3.connect(db)
    try:
        (row,) = con.execute("SELECT version_num FROM alembic_version").fetchall()
    finally:
        con.close()
    return row[0]


def test_a_new_catalog_starts_from_the_template_a_first_run_made(base, procs, tmp_path):
    import sqlite3

    import prefect

    cache = tmp_path / "cache"  # a user's first run: no template
    first = _one_target_run(base, tmp_path, "first", cache, procs)
    template = cache / "mana" / f"prefect-{prefect.__version__}.db"
    assert template.is_file()
    head = _revision(first / ".prefect" / "prefect.db")  # migrated by Prefect itself
    assert _revision(template) == head
    con = sqlite3.connect(template)  # the template holds no run of the first catalog
    try:
        assert con.execute("SELECT count(*) FROM flow_run").fetchone() == (0,)
        assert con.execute("SELECT count(*) FROM block_type").fetchone()[0] > 0  # registered
        con.execute("CREATE TABLE copied_from_the_template (x)")  # what a copy would carry
        con.commit()
    finally:
        con.close()
    second = _one_target_run(base, tmp_path, "second", cache, procs)
    con = sqlite3.connect(second / ".prefect" / "prefect.db")
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        assert con.execute("SELECT count(*) FROM flow_run").fetchone() == (1,)
    finally:
        con.close()
    assert "copied_from_the_template" in tables and _revision(second / ".prefect" / "prefect.db") == head
    assert not (second / ".prefect" / "memo_store.toml").exists()  # its block types came with it


def test_a_damaged_template_is_replaced_not_used(base, procs, tmp_path):
    import prefect

    cache = tmp_path / "cache"
    good = _one_target_run(base, tmp_path, "good", cache, procs)
    template = cache / "mana" / f"prefect-{prefect.__version__}.db"
    size = template.stat().st_size
    with open(template, "r+b") as f:  # cut short, as a full disk or a kill might leave it
        f.truncate(size // 2)
    cat = _one_target_run(base, tmp_path, "after-damage", cache, procs)
    head = _revision(good / ".prefect" / "prefect.db")
    assert _revision(cat / ".prefect" / "prefect.db") == head  # migrated, not a copy of half a file
    assert template.stat().st_size == size and _revision(template) == head  # made again, whole
    assert sorted(p.name for p in template.parent.iterdir()) == [template.name]  # no partial copies left


def test_a_profile_naming_a_server_that_is_down_is_one_line(base, procs, tmp_path):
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


def test_nightly_with_nothing_to_do_prints_a_line_per_recipe(served_run, base, prefect_server, procs):
    cat, summary, _, env = served_run
    args = [MANA, "nightly", "--catalog", cat, "--recipes", base / "recipes", "--runner", "threads"]
    rc, out, err = procs.run("nightly", args, env)
    assert rc == 0, err[-3000:]
    lines = out.strip().splitlines()
    assert lines == [
        "recipe tiny-elderly: 0 computed, 0 from cache, 2 already derived, 0 failed, 0 with warnings",
        "nightly: 0 computed, 0 failed, 0 with warnings, 0 broken recipe(s)",
    ], out
    assert not any(c in out for c in summary["clips"])
    # The nightly run's enrich subflow carries the kind of run.
    runs = _api(
        prefect_server, "/flow_runs/filter", {"flow_runs": {"tags": {"all_": ["nightly", "recipe:tiny-elderly"]}}}
    )
    assert runs and all(re.fullmatch(r"tiny-elderly \d{4}-\d\d-\d\d \d\d:\d\d", r["name"]) for r in runs)
    # Nothing failed: the nightly's run is Completed, and says what it did.
    with _client(prefect_server) as client:
        (parent_id,) = {client.read_task_run(r["parent_task_run_id"]).flow_run_id for r in runs}
        parent = client.read_flow_run(parent_id)
    assert parent.state.is_completed(), parent.state
    assert parent.state.message == "1 recipe(s): 0 computed, 0 from cache, 2 already derived"
    assert re.fullmatch(r"nightly recipes \d{4}-\d\d-\d\d \d\d:\d\d", parent.name), parent.name


@contextmanager
def _client(url: str):
    """Prefect's own client, on the session's server."""
    from prefect.client.orchestration import get_client
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings({PREFECT_API_URL: url}), get_client(sync_client=True) as client:
        yield client


def _logs(client, run_id, level: int, expect: int) -> list[str]:
    """The messages at ``level`` exactly of a flow run (logs reach the server in the background:
    a bounded wait for ``expect`` of them, then a second for any more)."""
    from prefect.client.schemas.filters import LogFilter, LogFilterFlowRunId, LogFilterLevel

    flt = LogFilter(flow_run_id=LogFilterFlowRunId(any_=[run_id]), level=LogFilterLevel(ge_=level, le_=level))
    deadline = time.monotonic() + 30
    while len(found := [entry.message for entry in client.read_logs(log_filter=flt)]) < expect:
        assert time.monotonic() < deadline, f"{len(found)} of {expect} log lines at level {level}: {found}"
        time.sleep(1)
    time.sleep(1)
    return [entry.message for entry in client.read_logs(log_filter=flt)]


def _artifact_keys(client, run_id) -> set[str]:
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterFlowRunId

    arts = client.read_artifacts(artifact_filter=ArtifactFilter(flow_run_id=ArtifactFilterFlowRunId(any_=[run_id])))
    return {a.key for a in arts if a.key}


def _catalog_key(cat: Path) -> str:
    return f"{cat.name}-{hashlib.sha256(str(cat.resolve()).encode()).hexdigest()[:8]}"


def test_failed_targets_fail_the_enrich_run_by_name(base, prefect_server, procs, tmp_path):
    cat = tmp_path / "feet-cat"
    shutil.copytree(base / "catalog", cat)
    (tmp_path / "bad-feet.toml").write_text(BAD_FEET)
    env = _user_env(tmp_path, PREFECT_HOME=str(_profile_home(tmp_path, prefect_server)))
    args = [MANA, "enrich", "--catalog", cat, "--recipe", tmp_path / "bad-feet.toml", "--format", "json"]
    rc, out, err = procs.run("enrich", args, env)
    # The command says it as before: status 1, the summary with the failure.
    assert rc == 1, err[-3000:]
    summary = json.loads(out)
    assert (summary["computed"], summary["failed"]) == (0, 1)
    assert "no joint named 'NoSuchAnkle'" in summary["failures"][0]["reason"]
    with _client(prefect_server) as client:
        run = client.read_flow_run(summary["run_id"])
        assert run.state.is_failed(), run.state
        assert run.state.message == f"1 of 1 target(s) failed: {WAVE} (0 computed, 0 from cache, 0 already derived)"
        errors = [m for m in _logs(client, run.id, 40, 1) if m.startswith("failed ")]
        assert errors == [f"failed {WAVE} ({summary['failures'][0]['target']}): {summary['failures'][0]['reason']}"]
        assert not [m for m in _logs(client, run.id, 30, 0) if m.startswith("warning ")]
        assert _artifact_keys(client, run.id) == {
            f"enrich-bad-feet-{_catalog_key(cat)}{s}" for s in ("", "-summary", "-report")
        }


def test_nightly_state_says_which_recipes_failed(base, prefect_server, procs, tmp_path):
    cat = tmp_path / "nightly-cat"
    shutil.copytree(base / "catalog", cat)
    ids = dict(query(Catalog(cat)).loc[:, ["name", "clip_id"]].itertuples(index=False))
    pairs = [[ids[f"dataset-2_{c}_normal_001"], ids[f"dataset-2_{c}_elderly_001"]] for c in ("walk", "run")]
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    (recipes / "bad-feet.toml").write_text(BAD_FEET)
    (recipes / "warned.toml").write_text(WARNED.replace("PAIRS", json.dumps(pairs)))
    (recipes / "zz-broken.toml").write_text('name = "broken"\n')
    env = _user_env(tmp_path, PREFECT_HOME=str(_profile_home(tmp_path, prefect_server)))
    args = [MANA, "nightly", "--catalog", cat, "--recipes", recipes, "--runner", "threads", "--format", "json"]
    rc, out, err = procs.run("nightly", args, env)
    assert rc == 1, err[-3000:]  # as before: a failed target or a broken recipe
    result = json.loads(out)
    assert [(r["recipe"], r["computed"], r["failed"]) for r in result["recipes"]] == [
        ("bad-feet", 0, 1),
        ("warned", 1, 0),
    ]
    by_recipe = {r["recipe"]: r for r in result["recipes"]}

    with _client(prefect_server) as client:
        from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterTags

        children = {
            r.name.split()[0]: r
            for r in client.read_flow_runs(
                flow_run_filter=FlowRunFilter(tags=FlowRunFilterTags(all_=["catalog:nightly-cat"]))
            )
            if r.parent_task_run_id
        }
        assert set(children) == {"bad-feet", "warned"}
        (parent_id,) = {client.read_task_run(r.parent_task_run_id).flow_run_id for r in children.values()}
        parent = client.read_flow_run(parent_id)
        assert parent.state.is_failed(), parent.state
        assert parent.state.message == (
            "2 of 3 recipe(s) failed: bad-feet (1 of 1 target(s) failed); "
            f"{recipes / 'zz-broken.toml'} (broken: {result['broken'][0]['reason']})"
        )
        # The task runs that stand for the recipes' runs in the nightly's are named for them.
        tasks = client.read_task_runs(flow_run_filter=FlowRunFilter(id={"any_": [parent_id]}))
        assert sorted(t.name for t in tasks) == ["enrich bad-feet", "enrich warned"]

        bad, warned = children["bad-feet"], children["warned"]
        assert bad.state.is_failed() and bad.state.message.startswith(f"1 of 1 target(s) failed: {WAVE} ("), bad.state
        assert warned.state.is_completed(), warned.state
        assert warned.state.message == "1 computed, 0 from cache, 0 already derived; 1 target(s) with warnings"
        (target,) = [row["target"] for row in by_recipe["warned"]["rows"]]
        warnings = [m for m in _logs(client, warned.id, 30, 1) if m.startswith("warning ")]
        assert warnings == [
            f"warning {WAVE} ({target}): example pair left out: {by_recipe['warned']['rows'][0]['verdict']}"
        ]
        assert not [m for m in _logs(client, warned.id, 40, 0) if m.startswith("failed ")]
        assert [m for m in _logs(client, bad.id, 40, 1) if m.startswith("failed ")] == [
            f"failed {WAVE} ({target}): {by_recipe['bad-feet']['failures'][0]['reason']}"
        ]
        key = _catalog_key(cat)
        assert _artifact_keys(client, warned.id) == {f"enrich-warned-{key}{s}" for s in ("", "-summary", "-report")}
        assert _artifact_keys(client, parent.id) == {f"nightly-summary-{key}"}


def _deployment(url: str, name: str) -> dict | None:
    try:
        return _api(url, f"/deployments/name/nightly/{name}")
    except OSError:
        return None


def test_serve_and_prefect_deploy_do_not_collide(base, prefect_server, procs, tmp_path):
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
    # Its scheduled runs are named while they wait, as they will be when they start (the
    # server's scheduler makes them: asked to now rather than on its next loop).
    _api(prefect_server, f"/deployments/{served['id']}/schedule", {})
    by_deployment = {
        "deployments": {"id": {"any_": [served["id"]]}},
        "flow_runs": {"state": {"type": {"any_": ["SCHEDULED"]}}},
    }
    deadline = time.monotonic() + 60
    while True:
        names = [r["name"] for r in _api(prefect_server, "/flow_runs/filter", by_deployment)]
        if names and all(re.fullmatch(r"nightly/mana-serve recipes \d{4}-\d\d-\d\d \d\d:\d\d", n) for n in names):
            break
        assert time.monotonic() < deadline, f"scheduled runs of nightly/mana-serve not named: {names}"
        time.sleep(1)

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

    # A run of the yaml's deployment, executed as a worker would (pull step, entrypoint), on a
    # catalog of its own: the yaml's tags cannot name the catalog, the run adds it; its name
    # says which deployment made it.
    yaml_cat = tmp_path / "yaml-cat"
    shutil.copytree(base / "catalog", yaml_cat)
    with _client(prefect_server) as client:
        params = {"catalog": str(yaml_cat), "recipes": str(base / "recipes")}
        run = client.create_flow_run_from_deployment(yaml_dep["id"], parameters=params)
    rc, _, err = procs.run("execute", [PREFECT, "flow-run", "execute", str(run.id)], env)
    assert rc == 0, err[-3000:]
    with _client(prefect_server) as client:
        done = client.read_flow_run(run.id)
    assert done.state.is_completed(), done.state
    assert re.fullmatch(r"nightly/nightly recipes \d{4}-\d\d-\d\d \d\d:\d\d", done.name), done.name
    assert {"mana", "nightly", "catalog:yaml-cat"} <= set(done.tags), done.tags


def test_local_timezone_is_an_iana_name(monkeypatch):
    from zoneinfo import ZoneInfo

    from flows.prefect_env import local_timezone

    monkeypatch.setenv("TZ", "Asia/Tokyo")
    assert local_timezone() == "Asia/Tokyo"
    monkeypatch.setenv("TZ", "Not/AZone")
    zone = local_timezone()  # the machine's (/etc/localtime) or UTC, never the bad name
    assert zone != "Not/AZone"
    ZoneInfo(zone)
