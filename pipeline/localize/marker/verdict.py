"""The verdict: detection's evidence -> one status, pixel and message, by the first rule of an
ordered list that holds. The order is the policy: a marker out of view before anything else (its
point has no depth), then whether the scene can be trusted (distortion, a new object), then how
many dots, and a faint mark only when there is no clear one."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

from ...errors import Status
from .config import MarkerConfig
from .result import public_blob

Pixel = tuple[float, float] | None


@dataclass
class Evidence:
    """What the rules read (input-grid pixels)."""
    dots: list[dict]                 # plausible dots, best first
    big_green: list[dict]            # green regions too large for a dot
    regions: list[dict]              # changed regions outside the dots
    changed_frac: float              # changed share of what the edit shows
    margin: list[dict]               # dots where the edit shows no input
    margin_wins: bool                # a margin dot outweighs the scene's best dot
    cut: bool                        # the best dot is cut by the edge of what the edit shows
    framing: str                     # " (the edit was re-framed: ...)" or ""
    find_faint: Callable[[], list[dict]]   # the faint dots, looked for only when a rule asks

    @property
    def best(self) -> dict | None:
        return self.dots[0] if self.dots else None

    @property
    def suggestion(self) -> Pixel:
        return tuple(self.best["pixel"]) if self.best else None

    @cached_property
    def faint(self) -> list[dict]:
        return self.find_faint()


@dataclass(frozen=True)
class Rule:
    status: Status
    when: Callable[[Evidence, MarkerConfig], bool]
    pixel: Callable[[Evidence], Pixel]
    message: Callable[[Evidence], str]
    blobs: Callable[[Evidence], list[dict]] | None = None   # reported instead of the dots


def _new_object(e: Evidence, cfg: MarkerConfig) -> bool:
    # a new object is one dominant blob of new colours; novel colours scattered among many altered
    # regions are a re-rendered scene (blur and shifts blend colours too)
    return bool(e.big_green or (e.regions and sum(r["area_px"] for r in e.regions if r["kind"] == "new_object")
                                >= cfg.new_object_share * sum(r["area_px"] for r in e.regions)))


def _out_of_view_message(e: Evidence) -> str:
    where = (f"at ({e.margin[0]['pixel'][0]:.0f}, {e.margin[0]['pixel'][1]:.0f}) on the input grid, outside the part of "
             "the scene the edit shows" if not e.cut else
             f"at ({e.best['pixel'][0]:.0f}, {e.best['pixel'][1]:.0f}), cut off by the edge of what the edit shows")
    return (f"the model cropped or padded the view and drew its marker {where}{e.framing}; that point has no "
            "depth to ground it - retry asking for the input's framing and aspect ratio, or click the point")


def _no_pixel(e: Evidence) -> Pixel:
    return None


RULES: tuple[Rule, ...] = (
    Rule(Status.MARKER_OUT_OF_VIEW, lambda e, cfg: bool(e.margin and not e.dots) or e.margin_wins or e.cut,
         _no_pixel, _out_of_view_message),
    Rule(Status.SCENE_DISTORTED, lambda e, cfg: e.changed_frac > cfg.distorted_frac, lambda e: e.suggestion,
         lambda e: (f"the edit changed {e.changed_frac:.0%} of the scene outside the marker{e.framing}; the model did "
                    "not keep the scene unchanged, so its marker cannot be trusted - retry or click the point")),
    Rule(Status.OBJECT_HALLUCINATED, _new_object, lambda e: e.suggestion,
         lambda e: "the edit added an object to the scene besides the marker; retry the model or click the point"),
    Rule(Status.SCENE_DISTORTED, lambda e, cfg: bool(e.regions), lambda e: e.suggestion,
         lambda e: "the edit altered part of the scene besides adding the marker; retry or click the point"),
    Rule(Status.AMBIGUOUS_MARKER,
         lambda e, cfg: len(e.dots) >= 2 and e.dots[1]["score"] >= cfg.ambiguous_ratio * e.dots[0]["score"], _no_pixel,
         lambda e: (f"the edit has {len(e.dots)} plausible markers, at "
                    + ", ".join(f"({b['pixel'][0]:.0f}, {b['pixel'][1]:.0f})" for b in e.dots[:4])
                    + "; pick one by clicking, or retry")),
    Rule(Status.OK, lambda e, cfg: e.best is not None, lambda e: e.suggestion,
         lambda e: f"marker at ({e.best['pixel'][0]:.1f}, {e.best['pixel'][1]:.1f}){e.framing}"),
    Rule(Status.FAINT_MARKER, lambda e, cfg: bool(e.faint), lambda e: tuple(e.faint[0]["pixel"]),
         lambda e: (f"only a faint green mark at ({e.faint[0]['pixel'][0]:.0f}, {e.faint[0]['pixel'][1]:.0f}); "
                    "confirm it or click the point"),
         blobs=lambda e: e.faint),
    Rule(Status.NO_MARKER, lambda e, cfg: True, _no_pixel,
         lambda e: "no neon-green marker found in the edited image; retry the model or click the point"),
)


def verdict(e: Evidence, cfg: MarkerConfig) -> tuple[Status, Pixel, str, list[dict] | None]:
    """(status, pixel, message, the blobs to report instead of the dots or None) of the first rule
    that holds (the last always does)."""
    for rule in RULES:
        if rule.when(e, cfg):
            blobs = None if rule.blobs is None else [public_blob(b) for b in rule.blobs(e)]
            return rule.status, rule.pixel(e), rule.message(e), blobs
    raise AssertionError("the last rule always holds")
