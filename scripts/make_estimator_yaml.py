#!/usr/bin/env python3
"""Rewrite the core section of config/estimator.yaml from the parameter specs
(imu_position/fusion/config.py): every key with its description and range as a comment.
The node-only section below it is kept as it is. test/test_fusion_config.py checks the
result mirrors the specs. Also rewrites the parameter table of docs/estimator.md."""
import json
import os
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from imu_position.fusion.config import ESTIMATOR_PARAMETERS  # noqa: E402

CORE = '    # --- fusion core\n'
NODE = '    # --- node only'


def core_section() -> str:
    lines = [CORE]
    for spec in ESTIMATOR_PARAMETERS:
        text = spec.description + (f' {spec.range_text()}' if spec.range_text() else '')
        if spec.read_only:
            text += ' (start-up only)'
        for line in textwrap.wrap(text, 92):
            lines.append(f'    # {line}\n')
        value = json.dumps(spec.default) if isinstance(spec.default, (str, bool)) \
            else repr(spec.default)
        lines.append(f'    {spec.name}: {value}\n')
    return ''.join(lines)


def docs_table() -> str:
    rows = ['| name | default | range | meaning |', '|---|---|---|---|']
    for spec in ESTIMATOR_PARAMETERS:
        d = spec.default
        shown = '""' if d == '' else str(d).lower() if isinstance(d, bool) else str(d)
        rows.append(f'| `{spec.name}` | {shown} | {spec.range_text()} | {spec.description}'
                    + (' Start-up only' if spec.read_only and 'Start-up only' not in
                       spec.description else '') + ' |')
    return '\n'.join(rows)


def main() -> int:
    path = os.path.join(ROOT, 'config', 'estimator.yaml')
    with open(path, encoding='utf-8') as f:
        text = f.read()
    head, _, rest = text.partition(CORE)
    node = rest[rest.index(NODE):]
    with open(path, 'w', encoding='utf-8') as f:
        f.write(head + core_section() + node)
    docs = os.path.join(ROOT, 'docs', 'estimator.md')
    with open(docs, encoding='utf-8') as f:
        text = f.read()
    start = text.index('| name | default | range | meaning |')
    end = text.index('\n\n', start)
    with open(docs, 'w', encoding='utf-8') as f:
        f.write(text[:start] + docs_table() + text[end:])
    return 0


if __name__ == '__main__':
    sys.exit(main())
