"""Launch files become validated data; every mistake names the file and the line."""

import re
from pathlib import Path

import pytest

from launch.plan import plan
from launch.spec import LaunchError, parse
from tests.conftest import launch, write

NODES = """
launch:
  - arg: {name: count, default: 5, description: how many}
  - arg: {name: fast, default: true}
  - node:
      name: ticker
      module: tests.nodes.ticker
      params: {count: $(var count), rate_hz: $(if $(var fast) 0 10)}
  - node: {name: sink, module: tests.nodes.sink, params: {result: /tmp/x.json, topic: /test/frames}}
"""


def test_substitutions_are_typed_and_eager(tmp_path):
    desc = parse(write(tmp_path / "a.yaml", NODES), {"count": "12", "fast": "false"})
    params = desc.nodes[0].spec.params
    assert params == {"count": 12, "rate_hz": 10}
    assert desc.values == {"count": 12, "fast": False}


def test_env_and_eq_substitutions(tmp_path, monkeypatch):
    monkeypatch.setenv("EMC_TEST_COUNT", "7")
    f = write(tmp_path / "e.yaml", """
        launch:
          - arg: {name: n, default: $(env EMC_TEST_COUNT)}
          - arg: {name: same, default: $(eq a a)}
          - node: {name: t, module: tests.nodes.ticker, params: {count: $(var n)}, if: $(var same)}
    """)
    desc = parse(f)
    assert desc.nodes[0].spec.params["count"] == 7


def test_include_and_group_conditions(tmp_path):
    write(tmp_path / "inner.yaml", """
        launch:
          - arg: {name: count}
          - node: {name: inner, module: tests.nodes.ticker, params: {count: $(var count)}}
    """)
    f = write(tmp_path / "outer.yaml", """
        launch:
          - arg: {name: extra, default: false}
          - include: {file: inner.yaml, args: {count: 3}}
          - group:
              if: $(var extra)
              launch:
                - node: {name: sink, module: tests.nodes.sink, params: {result: /tmp/r.json, topic: /test/frames}}
    """)
    assert [n.spec.name for n in parse(f).nodes] == ["inner"]
    assert [n.spec.name for n in parse(f, {"extra": "true"}).nodes] == ["inner", "sink"]


@pytest.mark.parametrize(
    "text, cli, expected",
    [
        ("launch:\n  - node: {name: a, module: m\n", {}, r"a\.yaml:\d+: YAML syntax error"),
        ("launch:\n  - node:\n      name: a\n      module: tests.nodes.ticker\n      respawnn: true\n", {},
         r"a\.yaml:5: node: respawnn: unknown key"),
        ("launch:\n  - arg: {name: src}\n", {}, r"a\.yaml:2: arg 'src' is required: pass src:=VALUE"),
        ("launch:\n  - arg: {name: src, default: 1}\n", {"sorce": "2"}, r"unknown argument 'sorce'"),
        ("launch:\n  - node: {name: a, module: x, respawn: maybe}\n", {}, r"a\.yaml:2: node: respawn:"),
        ("launch:\n  - node: {name: a, module: x, params: {c: $(var nope)}}\n", {}, r"\$\(var nope\) names no"),
        ("launch:\n  - nod: {name: a}\n", {}, r"a\.yaml:2: unknown launch entry 'nod'"),
        ("launch: []\nnodes: []\n", {}, r"a\.yaml:2: launch file: nodes: unknown key"),
    ],
)
def test_bad_launch_files_name_file_line_and_key(tmp_path, text, cli, expected):
    f = tmp_path / "a.yaml"
    f.write_text(text)
    with pytest.raises(LaunchError, match=expected):
        parse(f, cli)


@pytest.mark.parametrize(
    "node, expected",
    [
        ("{name: a, module: nodes.nosuch}", r"a\.yaml:2: node 'a': unknown node module 'nodes.nosuch'"),
        ("{name: a, module: tests.nodes.ticker, params: {cout: 3}}", r"a\.yaml:2: node 'a': params.cout: unknown"),
        ("{name: a, module: tests.nodes.ticker, params: {count: lots}}", r"params.count: Input should be"),
        ("{name: a, module: tests.nodes.relay}", r"input 'frames' subscribes to /test/frames, which no node"),
    ],
)
def test_planning_errors(tmp_path, node, expected):
    f = tmp_path / "a.yaml"
    f.write_text(f"launch:\n  - node: {node}\n")
    with pytest.raises(LaunchError, match=expected):
        plan(parse(f), tmp_path)


def test_type_mismatch_on_a_link_is_caught(tmp_path):
    f = write(tmp_path / "a.yaml", """
        launch:
          - node: {name: t, module: tests.nodes.ticker, remap: {/test/frames: /markers}}
          - node: {name: s, module: nodes.skeleton}
    """)
    with pytest.raises(LaunchError, match=r"expects MarkerSet but /markers carries Image"):
        plan(parse(f), tmp_path)


def test_plan_wires_endpoints_and_counts_subscribers(tmp_path):
    p = plan(parse(write(tmp_path / "a.yaml", NODES)), tmp_path)
    ticker, sink = p.nodes
    out = ticker.outputs["frames"]
    assert out["subscribers"] == {"reliable": 1, "latest": 0}
    assert sink.inputs["frames"]["endpoints"] == [out["endpoints"]["reliable"]]
    assert out["endpoints"]["reliable"].startswith(f"ipc://{tmp_path}")
    assert "/test/frames" in p.describe()


def test_cli_prints_one_line_and_exits_2(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("launch:\n  - node: {name: a, module: nodes.nosuch}\n")
    r = launch(str(f))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "bad.yaml:2" in r.stderr


def test_cli_show_args_and_print(tmp_path):
    f = write(tmp_path / "a.yaml", NODES)
    r = launch("--show-args", str(f))
    assert r.returncode == 0 and "count" in r.stdout and "how many" in r.stdout
    r = launch("--print", str(f), "count:=4")
    assert r.returncode == 0 and "param count = 4" in r.stdout
    r = launch(str(f), "--print", "count:=5")  # options between the arguments, as users type them
    assert r.returncode == 0 and "param count = 5" in r.stdout, r.stderr
    assert "ticker" in r.stdout and "/test/frames" in r.stdout


def test_launch_file_found_by_name_in_launch_dir():
    r = launch("--print", "full_body", "frames:=3")
    assert r.returncode == 0, r.stderr
    assert "skeleton" in r.stdout and Path("launch/full_body.yaml").name in r.stdout
    # a lossless run schedules its nodes for throughput, a live one keeps the default policy
    assert "render  (nodes.render)  [nice 10, scheduling batch]" in r.stdout
    assert "capture  (nodes.capture)  [required, scheduling batch]" in r.stdout
    live = launch("--print", "full_body", "realtime:=true")
    assert "render  (nodes.render)  [nice 10]" in live.stdout and "scheduling" not in live.stdout


TYPED = """
launch:
  - arg: {name: count, default: 5, type: int, min: 1, max: 9, description: how many}
  - arg: {name: gain, default: 0.5, type: float, min: 0}
  - arg: {name: fast, default: true, type: bool}
  - arg: {name: mode, default: a, choices: [a, b]}
  - arg: {name: out, default: out, type: folder}
  - node: {name: ticker, module: tests.nodes.ticker, params: {count: $(var count)}}
"""


def test_typed_arguments_take_valid_values(tmp_path):
    desc = parse(write(tmp_path / "a.yaml", TYPED), {"count": "9", "gain": "2", "fast": "false", "mode": "b",
                                                      "out": str(tmp_path / "new" / "deeper")})
    assert desc.values["count"] == 9 and desc.values["gain"] == 2.0 and desc.values["fast"] is False
    assert not (tmp_path / "new").exists()  # parsing makes nothing
    desc.make_folders()
    assert (tmp_path / "new" / "deeper").is_dir() and not list((tmp_path / "new" / "deeper").iterdir())


@pytest.mark.parametrize("name, value, expected", [
    ("count", "0", r"a\.yaml:2: count:=0: input should be greater than or equal to 1; pass count:=N, 1 to 9 "
                   r"\(how many\)"),
    ("count", "-1", r"count:=-1: input should be greater than or equal to 1"),
    ("count", "10", r"count:=10: input should be less than or equal to 9"),
    ("count", "2.5", r"count:=2.5: input should be a valid integer"),
    ("count", "true", r"count:=true: input should be a valid integer"),
    ("count", "many", r"count:=many: input should be a valid integer"),
    ("gain", "-0.1", r"a\.yaml:3: gain:=-0.1: input should be greater than or equal to 0; pass gain:=X >= 0"),
    ("gain", ".nan", r"gain:=nan: input should be a finite number"),
    ("fast", "maybe", r"a\.yaml:4: fast:=maybe: input should be a valid boolean; pass fast:=true\|false"),
    ("mode", "c", r"a\.yaml:5: mode:=c: input should be 'a' or 'b'; pass mode:=a \| b"),
    ("out", "", r"a\.yaml:6: out:=: string should have at least 1 character"),
])
def test_bad_argument_values_name_the_argument_and_what_to_pass(tmp_path, name, value, expected):
    with pytest.raises(LaunchError, match=expected):
        parse(write(tmp_path / "a.yaml", TYPED), {name: value})


def test_a_folder_under_a_file_is_refused_without_making_anything(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(LaunchError, match=rf"out:={tmp_path}/file/sub: {tmp_path}/file is a file, not a folder"):
        parse(write(tmp_path / "a.yaml", TYPED), {"out": str(tmp_path / "file" / "sub")})


@pytest.mark.parametrize("args, expected", [
    (["frames:=-1"], r"full_body\.yaml:\d+: frames:=-1: input should be greater than or equal to 0; pass frames:=N"),
    (["frames:=ten"], r"frames:=ten: input should be a valid integer"),
    (["height:=0"], r"height:=0: input should be greater than or equal to 0.3"),
    (["skeleton:=cmu"], r"skeleton:=cmu: input should be 'members' or 'mixamo'"),
    (["out:=/proc/emc-test/out"], r"out:=/proc/emc-test/out: cannot make or write this folder \(No such file or "
                                  r"directory\); pass out:= a folder you can write"),
    (["out:={tmp}/file/out"], r"out:={tmp}/file/out: {tmp}/file is a file, not a folder"),
])
def test_bad_run_arguments_are_one_line_exit_2_and_write_nothing(tmp_path, args, expected):
    """The product's own launch file, run as a user would (not --print): stopped before any node starts."""
    (tmp_path / "file").write_text("x")
    args = [a.format(tmp=tmp_path) for a in args]
    out = [] if any(a.startswith("out:=") for a in args) else [f"out:={tmp_path / 'run'}"]
    r = launch("full_body.yaml", *args, *out, "--log-dir", str(tmp_path / "logs"), timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert re.search(expected.format(tmp=tmp_path), r.stderr), r.stderr
    assert not (tmp_path / "run").exists() and not (tmp_path / "logs").exists()
    assert not Path("/proc/emc-test").exists() and (tmp_path / "file").read_text() == "x"


def test_an_include_with_a_namespace_gets_its_own_node_names_and_topics(tmp_path):
    """One file included once per camera: nodes NS_NAME, every topic but /stats under /NS/, links inside it."""
    write(tmp_path / "chain.yaml", """
        launch:
          - arg: {name: count, default: 3}
          - node: {name: ticker, module: tests.nodes.ticker, params: {count: $(var count)}}
          - node: {name: sink, module: tests.nodes.sink, params: {result: /tmp/x.json, topic: /test/frames}}
    """)
    f = write(tmp_path / "rig.yaml", """
        launch:
          - include: {file: chain.yaml, namespace: cam0}
          - include: {file: chain.yaml, namespace: cam1, args: {count: 5}}
          - node: {name: sink, module: tests.nodes.sink, params: {result: /tmp/y.json, topic: /cam1/test/frames}}
    """)
    desc = parse(f)
    assert [n.spec.name for n in desc.nodes] == ["cam0_ticker", "cam0_sink", "cam1_ticker", "cam1_sink", "sink"]
    assert desc.nodes[2].spec.params["count"] == 5
    p = plan(desc, tmp_path)
    assert p.topics["/cam0/test/frames"]["subscribers"] == [("cam0_sink", "reliable")]
    assert sorted(s for s, _ in p.topics["/cam1/test/frames"]["subscribers"]) == ["cam1_sink", "sink"]
    assert "/test/frames" not in p.topics
    assert len(p.topics["/stats"]["publishers"]) == 5  # /stats stays shared
    nested = write(tmp_path / "outer.yaml", """
        launch:
          - include: {file: rig.yaml, namespace: site}
    """)
    outer = plan(parse(nested), tmp_path)  # the whole rig moves under /site/, its links with it
    assert sorted(s for s, _ in outer.topics["/site/cam1/test/frames"]["subscribers"]) == ["site_cam1_sink",
                                                                                          "site_sink"]
    assert outer.nodes[0].name == "site_cam0_ticker" and outer.nodes[0].source.spec.namespace == "site/cam0"
    bad = write(tmp_path / "bad.yaml", """
        launch:
          - include: {file: chain.yaml, namespace: "cam 0"}
    """)
    with pytest.raises(LaunchError, match=r"bad.yaml:2: include: namespace"):
        parse(bad)
