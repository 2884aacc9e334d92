"""Localizers: image + instruction -> pixel on the input grid (or a failure status).

Backends register by name (see base.register_localizer); heavy or HTTP dependencies are imported
lazily by the backend modules themselves.
"""
from .base import (LocalizationResult, Localizer, available_localizers, get_localizer,  # noqa: F401
                   register_localizer)
