"""Writing result files atomically: the public names of :mod:`social_party_env._io`.

Every file appears whole or not at all, with mode 0644, and a failed write leaves no
temporary file (see :mod:`social_party_env._io`). For scripts and examples:
:func:`atomic_path` (a temporary path for writers that want a file name),
:func:`write_text`, :func:`write_json`.
"""

from social_party_env._io import FILE_MODE, atomic_path, atomic_write, write_json, write_text

__all__ = ["FILE_MODE", "atomic_path", "atomic_write", "write_json", "write_text"]
