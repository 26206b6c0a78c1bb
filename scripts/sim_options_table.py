#!/usr/bin/env python3
"""Prints the Markdown table of every `wami simulate` option with its value in each preset.

Usage: scripts/sim_options_table.py build/bin/wami > table.md   (docs/simulator.md embeds the output)
"""
import json
import re
import subprocess
import sys


def flatten(node, prefix=""):
    for key, value in node.items():
        if isinstance(value, dict):
            yield from flatten(value, prefix + key + ".")
        else:
            yield prefix + key, value


def main():
    wami = sys.argv[1] if len(sys.argv) > 1 else "build/bin/wami"
    presets = ["demo", "test", "clif"]
    values = {}
    for p in presets:
        out = subprocess.run([wami, "simulate", "--preset", p, "--dump-config"], check=True, capture_output=True, text=True)
        values[p] = dict(flatten(json.loads(out.stdout)))
    help_text = subprocess.run([wami, "simulate", "--help"], check=True, capture_output=True, text=True).stdout
    helps = {}
    lines = help_text.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"\s+--([\w.]+) \w+=\S*\s*(.*)", line)
        if not m or m.group(1) not in values["demo"]:
            continue
        text = m.group(2).strip()
        if not text and i + 1 < len(lines):
            text = lines[i + 1].strip()
        helps[m.group(1)] = text
    print("| option | demo | test | clif | meaning |")
    print("| --- | --- | --- | --- | --- |")
    for name in values["demo"]:
        cells = []
        for p in presets:
            v = values[p][name]
            cells.append(str(v).lower() if isinstance(v, bool) else str(v))
        diff = [c if (i == 0 or c != cells[0]) else "" for i, c in enumerate(cells)]
        print(f"| `{name}` | {diff[0]} | {diff[1]} | {diff[2]} | {helps.get(name, '')} |")


if __name__ == "__main__":
    main()
