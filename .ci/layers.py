#!/usr/bin/env python3
"""The layer rule, checked from `cargo metadata`.

Every workspace crate belongs to one layer; a crate may depend (normal or
build dependencies) only on crates of its own layer or a lower one, and a node
never depends on the simulator, although the simulator sits below the nodes.
Dev-dependencies are not checked: tests may bring the simulator to a node.

    python3 .ci/layers.py                 # exit 1, naming each forbidden edge
    python3 .ci/layers.py --metadata F    # check a saved `cargo metadata` JSON
    python3 .ci/test_layers.py            # shows it fails on added forbidden edges

The table below is the one ARCHITECTURE.md draws; a crate missing from it
fails the check, so a new crate has to be placed.
"""
import argparse
import json
import subprocess
import sys

# Lowest first.
LAYERS = ["wire", "cores", "sim", "nodes", "experiments", "cli"]

CRATES = {
    "homeseek-keyexprs": "wire",
    "homeseek-assets": "cores",
    "homeseek-words": "cores",
    "homeseek-store": "cores",
    "homeseek-search": "cores",
    "homeseek-vision": "cores",
    "homeseek-dualcam": "cores",
    "homeseek-ptz": "cores",
    "homeseek-rfid": "cores",
    "homeseek-deploy": "cores",
    "homeseek-escalation": "cores",
    "homeseek-cloud-recognise": "cores",
    "homeseek-sim": "sim",
    "homeseek-zenoh": "nodes",
    "homeseek-gateway": "nodes",
    "homeseek-recorder": "nodes",
    "homeseek-dualcam-node": "nodes",
    "homeseek-agent": "nodes",
    "homeseek-manager": "nodes",
    "homeseek-doctor": "nodes",
    "homeseek-cloud": "nodes",
    "homeseek-experiments": "experiments",
    "homeseek": "cli",
}

# Edges forbidden whatever the layers say: (from layer, to layer, why).
BANNED = [("nodes", "sim", "a node never uses the simulator; the CLI hands it a simulated source or backend through a core's trait")]


def edges(metadata):
    """(crate, dependency, kind) for every dependency between workspace crates."""
    members = set(metadata["workspace_members"])
    names = {p["name"] for p in metadata["packages"] if p["id"] in members}
    for p in metadata["packages"]:
        if p["id"] not in members:
            continue
        for d in p["dependencies"]:
            if d["name"] in names:
                yield p["name"], d["name"], d.get("kind") or "normal"


def check(metadata):
    """The problems, one sentence each."""
    problems = []
    members = set(metadata["workspace_members"])
    for p in metadata["packages"]:
        if p["id"] in members and p["name"] not in CRATES:
            problems.append(f"{p['name']} is in no layer: place it in .ci/layers.py (and ARCHITECTURE.md)")
    for crate, dep, kind in edges(metadata):
        if kind == "dev" or crate not in CRATES or dep not in CRATES:
            continue
        a, b = CRATES[crate], CRATES[dep]
        if LAYERS.index(b) > LAYERS.index(a):
            problems.append(f"{crate} ({a}) depends on {dep} ({b}), a layer above it")
        for fa, fb, why in BANNED:
            if a == fa and b == fb:
                problems.append(f"{crate} ({a}) depends on {dep} ({b}): {why}")
    return problems


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--metadata", help="a saved `cargo metadata --format-version 1` JSON (default: run cargo)")
    a = ap.parse_args()
    if a.metadata:
        with open(a.metadata) as f:
            metadata = json.load(f)
    else:
        out = subprocess.run(
            ["cargo", "metadata", "--format-version", "1", "--no-deps", "--locked"],
            check=True, stdout=subprocess.PIPE, text=True,
        ).stdout
        metadata = json.loads(out)
    problems = check(metadata)
    for p in problems:
        print(f"layer rule: {p}", file=sys.stderr)
    if problems:
        sys.exit(1)
    n = sum(1 for _ in edges(metadata))
    print(f"layer rule holds: {len(CRATES)} crates in {len(LAYERS)} layers, {n} workspace edges")


if __name__ == "__main__":
    main()
