"""Launch files become validated data; every mistake names the file and the line."""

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
