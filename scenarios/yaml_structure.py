"""Finds where a scenario's YAML strays from its schema, before ``yaml_load_typed`` reads it.

``yaml_load_typed`` reports only "The fields ['x'] were unknown to the schema" without saying
where; walking the raw YAML against the schema first names the full key path (and a misplaced
scalar's field) for the error message.
"""

import dataclasses
import difflib
import types
import typing

import yaml


def load_tag_tolerant(text: str):
    """Parses YAML text, keeping Drake's variant tags (``!Rpy``) as tagged values."""
    return yaml.load(text, Loader=_TagTolerantLoader)


def find_structure_error(value, schema, path: str = "") -> str | None:
    """Returns a message for the first unknown key or misplaced scalar under ``path``, else None.

    Args:
        value: The raw YAML value (from :func:`load_tag_tolerant`).
        schema: The dataclass (or Drake serializable type) it should load into.
        path: The dotted key path of ``value`` (empty at the top level).
    """
    return _find_structure_error(value, schema, path)


class _Tagged:
    def __init__(self, tag: str, value):
        self.tag = tag
        self.value = value


class _TagTolerantLoader(yaml.SafeLoader):
    """A SafeLoader that keeps Drake's variant tags (``!Rpy``, ``!FovDegrees``) as ``_Tagged``."""


def _construct_tagged(loader: yaml.SafeLoader, tag_suffix: str, node: yaml.Node) -> _Tagged:
    if isinstance(node, yaml.MappingNode):
        value = loader.construct_mapping(node, deep=True)
    elif isinstance(node, yaml.SequenceNode):
        value = loader.construct_sequence(node, deep=True)
    else:
        value = loader.construct_scalar(node)
    return _Tagged(tag_suffix, value)


_TagTolerantLoader.add_multi_constructor("!", _construct_tagged)


def _schema_fields(schema) -> dict[str, object] | None:
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {field.name: hints[field.name] for field in dataclasses.fields(schema)}
    fields = getattr(schema, "__fields__", None)
    if isinstance(fields, tuple):
        return {field.name: field.type for field in fields}
    return None


def _resolve_union(schema, value):
    """Returns (member type, untagged value) for a Union/Optional schema, or the schema itself."""
    tag = value.tag if isinstance(value, _Tagged) else None
    if isinstance(value, _Tagged):
        value = value.value
    if typing.get_origin(schema) in (typing.Union, types.UnionType):
        members = [member for member in typing.get_args(schema) if member is not type(None)]
        if tag is not None:
            for member in members:
                if getattr(member, "__name__", None) == tag:
                    return member, value
            return None, value
        return (members[0] if members else None), value
    return schema, value


def _scalar_type_error(value, schema) -> str | None:
    """Returns what a scalar field should have been when ``value`` does not fit, else None."""
    is_bool = isinstance(value, bool)
    if schema is float and (is_bool or not isinstance(value, int | float)):
        return "a number"
    if schema is int and (is_bool or not isinstance(value, int)):
        return "an integer"
    if schema is bool and not is_bool:
        return "true or false"
    if schema is str and not isinstance(value, str):
        return "a string"
    return None


def _find_structure_error(value, schema, path: str) -> str | None:
    """Returns a message for the first unknown key or misplaced scalar under ``path``, else None."""
    schema, value = _resolve_union(schema, value)
    if schema is None or value is None:
        return None
    origin = typing.get_origin(schema)
    where = repr(path) if path else "the top level"
    scalar_error = _scalar_type_error(value, schema)
    if scalar_error is not None:
        return f"{where} must be {scalar_error}, got {value!r}"
    if origin is dict:
        if not isinstance(value, dict):
            return f"{where} must be a mapping, got {value!r}"
        _, value_type = typing.get_args(schema)
        for key, child in value.items():
            found = _find_structure_error(child, value_type, f"{path}.{key}" if path else str(key))
            if found:
                return found
        return None
    if origin is list:
        if not isinstance(value, list):
            return f"{where} must be a list, got {value!r}"
        (value_type,) = typing.get_args(schema)
        for index, child in enumerate(value):
            found = _find_structure_error(child, value_type, f"{path}[{index}]")
            if found:
                return found
        return None
    fields = _schema_fields(schema)
    if fields is None:
        return None
    if not isinstance(value, dict):
        return f"{where} must be a mapping of {', '.join(fields)}; got {value!r}"
    for key, child in value.items():
        key_path = f"{path}.{key}" if path else str(key)
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f" (known: {', '.join(fields)})"
            return f"unknown key {key_path!r}{hint}"
        found = _find_structure_error(child, fields[key], key_path)
        if found:
            return found
    return None
