"""What a render did: counts of one run (:class:`RenderSummary`), and why an image that had depth
got no reflections, read from its params line."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .record import PIPELINE_FILE, read_header, read_params

__all__ = ["NOT_FIRED", "NO_GROUND", "NO_LIGHTS", "RenderSummary", "lacks_depth", "no_reflection_reason", "summarise"]

# why an image rendered with depth got no reflections, from its record (DayToNightParams.to_dict())
NOT_FIRED = "light stage did not fire"  # bpg_fired false: no lights, hence no reflections
NO_GROUND = "no ground plane for the metric scale"  # bpg.scale_fallback: up-to-scale depth left unlit
NO_LIGHTS = "no light placed"  # bpg.light_mask all false


def lacks_depth(line: dict, uses_depth: bool) -> bool:
    """Whether the image of params ``line``, in a run with depth if ``uses_depth``, was rendered
    without any: its depth folder had no map for it and the run has no depth model."""
    return uses_depth and line["depth"] is None and line.get("depth_model") is None


def no_reflection_reason(line: dict) -> str | None:
    """Why the image of params ``line`` got no reflections although it had depth (a depth map or
    the depth model's): :data:`NOT_FIRED`, :data:`NO_GROUND` or :data:`NO_LIGHTS`; None if it
    had no depth or got reflections."""
    if line.get("depth") is None and line.get("depth_model") is None:
        return None
    params = line["params"]
    if not params["bpg_fired"][0]:
        return NOT_FIRED
    if params["bpg"]["scale_fallback"][0]:
        return NO_GROUND
    if not any(params["bpg"]["light_mask"][0]):
        return NO_LIGHTS
    return None


@dataclasses.dataclass
class RenderSummary:
    """Counts of one run: ``total`` images found, ``rendered`` now, ``skipped`` (done before),
    ``failed`` as ``(relative path, message)`` pairs, ``without_depth``: the relative paths
    rendered now without reflections because the depth folder had no map for them (and there was
    no depth model), and ``no_reflections``: ``{reason: relative paths}`` of those rendered with
    depth that still got no reflection (:func:`no_reflection_reason`)."""

    total: int = 0
    rendered: int = 0
    skipped: int = 0
    failed: list = dataclasses.field(default_factory=list)
    without_depth: list = dataclasses.field(default_factory=list)
    no_reflections: dict = dataclasses.field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        """0, unless nothing could be rendered (no images, or every image left failed): 2."""
        if self.total == 0 or (self.failed and self.rendered == 0 and self.skipped == 0):
            return 2
        return 0

    def count(self, line: dict, uses_depth: bool) -> None:
        """Count the saved image of params ``line`` as rendered (a run with depth when ``uses_depth``)."""
        self.rendered += 1
        if lacks_depth(line, uses_depth):
            self.without_depth.append(line["path"])
        reason = no_reflection_reason(line)
        if reason is not None:
            self.no_reflections.setdefault(reason, []).append(line["path"])

    def __str__(self) -> str:
        notes = []
        if self.without_depth:
            notes.append(f"{len(self.without_depth)} without a depth map: no reflections")
        if self.no_reflections:
            reasons = ", ".join(f"{len(paths)} {reason}" for reason, paths in sorted(self.no_reflections.items()))
            notes.append(f"{sum(map(len, self.no_reflections.values()))} with depth but no reflections: {reasons}")
        detail = f" ({'; '.join(notes)})" if notes else ""
        return (
            f"rendered {self.rendered}{detail}, skipped {self.skipped} (already done), "
            f"failed {len(self.failed)} of {self.total} image(s)"
        )


def summarise(output_dir) -> RenderSummary:
    """The summary of every image recorded in ``OUTPUT_DIR/params.jsonl`` (its last line each), as
    if rendered by one run: ``total`` and ``rendered`` count them; ``without_depth`` and
    ``no_reflections`` as :class:`RenderSummary`."""
    uses_depth = read_header(Path(output_dir) / PIPELINE_FILE)["uses_depth"]
    summary = RenderSummary()
    for line in read_params(output_dir).values():
        summary.total += 1
        summary.count(line, uses_depth)
    return summary
