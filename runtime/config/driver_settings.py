"""A driver's settings from its YAML section: the generic section builder (``sections.build``).

Kept as the import path the callers have used; ``wmr.runtime.config.sections`` holds the mechanism
(every declared section, drivers' settings included) and ``section_from_dict`` for a plain dict.
"""

from __future__ import annotations

from wmr.runtime.config.sections import build_settings, section_from_dict

__all__ = ["build_settings", "section_from_dict"]
