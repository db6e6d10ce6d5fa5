"""What every verification stage starts from: the campaign, its requirements, and JSON out.

    from drivesynth.verify.inputs import as_campaign, load_campaign_requirements, to_json
    camp = as_campaign("ci")                     # a name, a path, a Campaign or None (default)
    reqs = load_campaign_requirements(camp)      # checked against the indices and the controllers
"""

from __future__ import annotations

import json
import math
import os

from drivesynth.spec.campaign import Campaign, campaign_path, load_campaign
from drivesynth.spec.requirements import Requirements, load_requirements
from drivesynth.verify.verdicts import check_requirements

__all__ = ["as_campaign", "load_campaign_requirements", "to_json"]


def as_campaign(campaign: Campaign | str | os.PathLike | None) -> Campaign:
    """A campaign from a Campaign, a path, a name in verification/campaigns/ or None (default).

    Parameters
    ----------
    campaign : Campaign, str, path or None

    Returns
    -------
    Campaign
    """
    if isinstance(campaign, Campaign):
        return campaign
    return load_campaign(campaign_path(campaign))


def load_campaign_requirements(campaign: Campaign) -> list[Requirements]:
    """The campaign's requirement files, each checked against its indices and controllers.

    Parameters
    ----------
    campaign : Campaign

    Returns
    -------
    list of Requirements

    Raises
    ------
    drivesynth.base.errors.SpecError
        For an unknown index or controller name.
    """
    out = []
    for p in campaign.requirement_paths:
        r = load_requirements(p)
        check_requirements(r, campaign.controllers)
        out.append(r)
    return out


def _json_clean(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_clean(v) for v in x]
    if hasattr(x, "item"):          # numpy scalars
        return _json_clean(x.item())
    return x


def to_json(obj) -> str:
    """JSON text of ``obj`` (indented, NaN and infinities as null, numpy scalars as numbers)."""
    return json.dumps(_json_clean(obj), indent=2, allow_nan=False) + "\n"
