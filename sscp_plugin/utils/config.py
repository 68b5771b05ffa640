"""Config helpers shared by the library and the tools."""
import copy
from typing import Any, Mapping

__all__ = ['to_plain']


def to_plain(value: Any) -> Any:
    """Deep copy of a config tree with ConfigDicts turned into plain dicts.

    Mappings (``ConfigDict``, ``Config`` and anything with ``to_dict()``)
    become ``dict``; lists and tuples keep their type, their items are
    converted; other values are deep-copied, so the result shares nothing
    with the input (safe to merge into, JSON-dump or modify).

    Args:
        value: A config, config entry or any nesting of them.

    Returns:
        The plain copy.

    Examples:
        >>> from mmengine.config import ConfigDict
        >>> to_plain([ConfigDict(type='A', keys=('prior', ))])
        [{'type': 'A', 'keys': ('prior',)}]
    """
    if hasattr(value, 'to_dict'):
        value = value.to_dict()
    if isinstance(value, Mapping):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        items = [to_plain(v) for v in value]
        if hasattr(value, '_fields'):  # a namedtuple takes its fields
            return type(value)(*items)
        return type(value)(items)
    return copy.deepcopy(value)
