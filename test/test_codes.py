"""One result vocabulary: every code is declared once, described, and documented.

Each layer declares its codes as a :class:`pkm_control.outcome.CodeEnum`
(conditions every layer meets are in ``outcome.CommonCode``); this test
imports the whole package, collects every such enum and checks that a code
name is declared in exactly one of them, that each member has a
description, and that README lists it.  The kinematics' per-point
``PointStatus`` (integers, stored in arrays) is checked the same way, and
the guard reports each of its failures under the same name.
"""

import enum
import importlib
import os
import pkgutil
import re

import pkm_control
from pkm_control.kinematics import PointStatus, status_reason
from pkm_control.outcome import CodeEnum

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _all_code_enums():
    for info in pkgutil.walk_packages(pkm_control.__path__, 'pkm_control.'):
        if '.testing' in info.name:
            continue  # the pytest plugin registers hooks on import
        importlib.import_module(info.name)
    found, todo = [], [CodeEnum]
    while todo:
        cls = todo.pop()
        for sub in cls.__subclasses__():
            todo.append(sub)
            if len(sub.__members__):
                found.append(sub)
    return found


ENUMS = _all_code_enums()


def _readme_codes():
    text = open(os.path.join(REPO, 'README.md')).read()
    return set(re.findall(r'`([A-Z][A-Z0-9_]+)`', text))


def test_every_layer_declares_its_codes():
    modules = {cls.__module__.split('.')[1] for cls in ENUMS}
    for layer in ('outcome', 'planning', 'runtime', 'tools'):
        assert layer in modules, f'no CodeEnum in pkm_control.{layer}: {sorted(modules)}'


def test_a_code_name_is_declared_in_one_enum_only():
    owner = {}
    for cls in ENUMS:
        for name in cls.__members__:
            assert name not in owner, (f'{name} is declared in {owner[name].__qualname__} '
                                       f'and in {cls.__qualname__}')
            owner[name] = cls


def test_a_code_value_is_its_name_and_it_is_upper_snake():
    for cls in ENUMS:
        for name, member in cls.__members__.items():
            assert member.value == name, f'{cls.__qualname__}.{name} = {member.value!r}'
            assert re.fullmatch(r'[A-Z][A-Z0-9_]*', name), name


def test_every_code_is_described():
    for cls in ENUMS:
        for name, member in cls.__members__.items():
            assert isinstance(member.description, str) and len(member.description) > 10, \
                f'{cls.__qualname__}.{name} has no description'


def test_every_code_is_in_readme():
    documented = _readme_codes()
    missing = [f'{cls.__qualname__}.{name}' for cls in ENUMS for name in cls.__members__
               if name not in documented]
    missing += [f'PointStatus.{s.name}' for s in PointStatus if s.name not in documented]
    assert not missing, f'codes README does not list: {", ".join(missing)}'


def test_point_status_has_a_reason_each():
    for status in PointStatus:
        assert status_reason(status), status
    assert issubclass(PointStatus, enum.IntEnum)
