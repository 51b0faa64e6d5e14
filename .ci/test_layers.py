#!/usr/bin/env python3
"""The layer check fails on a deliberately added forbidden edge, naming it,
and passes on the workspace as it is."""
import copy
import json
import os
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import layers  # noqa: E402


def metadata():
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps", "--locked"],
        check=True, stdout=subprocess.PIPE, text=True, cwd=os.path.dirname(HERE),
    ).stdout
    return json.loads(out)


def add_edge(m, crate, dep, kind=None):
    m = copy.deepcopy(m)
    for p in m["packages"]:
        if p["name"] == crate:
            p["dependencies"].append({"name": dep, "kind": kind})
    return m


def run_script(m):
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(m, f)
    try:
        return subprocess.run(
            [sys.executable, os.path.join(HERE, "layers.py"), "--metadata", f.name],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
    finally:
        os.unlink(f.name)


class LayerRule(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.m = metadata()

    def test_the_workspace_keeps_the_rule(self):
        self.assertEqual(layers.check(self.m), [])

    def test_a_core_depending_on_a_node_fails_naming_the_edge(self):
        r = run_script(add_edge(self.m, "homeseek-store", "homeseek-gateway"))
        self.assertEqual(r.returncode, 1)
        self.assertIn("homeseek-store (cores) depends on homeseek-gateway (nodes), a layer above it", r.stderr)

    def test_a_node_depending_on_the_simulator_fails_naming_the_edge(self):
        r = run_script(add_edge(self.m, "homeseek-agent", "homeseek-sim"))
        self.assertEqual(r.returncode, 1)
        self.assertIn("homeseek-agent (nodes) depends on homeseek-sim (sim)", r.stderr)

    def test_the_wire_contract_depending_on_a_core_fails(self):
        r = run_script(add_edge(self.m, "homeseek-keyexprs", "homeseek-store", "build"))
        self.assertEqual(r.returncode, 1)
        self.assertIn("homeseek-keyexprs (wire) depends on homeseek-store (cores)", r.stderr)

    def test_a_test_may_bring_the_simulator_to_a_node(self):
        self.assertEqual(layers.check(add_edge(self.m, "homeseek-agent", "homeseek-sim", "dev")), [])

    def test_a_crate_in_no_layer_fails(self):
        m = copy.deepcopy(self.m)
        p = copy.deepcopy(m["packages"][0])
        p["name"], p["id"], p["dependencies"] = "homeseek-new", "homeseek-new 0.1.0", []
        m["packages"].append(p)
        m["workspace_members"].append(p["id"])
        self.assertIn("homeseek-new is in no layer: place it in .ci/layers.py (and ARCHITECTURE.md)", layers.check(m))


if __name__ == "__main__":
    unittest.main()
