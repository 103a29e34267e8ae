"""README tells the truth about the code: its generated tables and its layout.

The parameter and code tables are rendered from the specs and enums
(:mod:`pkm_control.tools.doc_tables`); the layout section names every
module of the package.
"""

import os
import pkgutil
import re

import pkm_control
from pkm_control.tools import doc_tables

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(REPO, 'README.md')


def _readme():
    with open(README) as stream:
        return stream.read()


def test_every_table_has_its_block():
    text = _readme()
    for name in doc_tables.TABLES:
        assert doc_tables.BEGIN.format(name) in text, f'README has no generated block {name}'


def test_generated_tables_match_the_code():
    diff = doc_tables.update(README, write=False)
    assert not diff, ('README tables differ from the code; run '
                      '`python -m pkm_control.tools.doc_tables --write`:\n' + diff)


def test_layout_names_every_module():
    text = _readme()
    layout = text[text.index('## Layout'):]
    missing = []
    for info in pkgutil.walk_packages(pkm_control.__path__, 'pkm_control.'):
        leaf = info.name.rsplit('.', 1)[1]
        if leaf.startswith('__'):
            continue  # __main__: the package's `python -m` entry
        shown = f'{leaf}/' if info.ispkg else f'{leaf}.py'
        if not re.search(r'(?<![\w/])' + re.escape(shown), layout):
            missing.append(info.name)
    assert not missing, f'README layout does not show: {", ".join(missing)}'
