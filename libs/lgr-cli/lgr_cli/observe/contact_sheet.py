"""A contact sheet per viewpoint: the 8 views with their detections and the ranker's answer.

    lgr contact-sheet run.mcap --out sheets/ [--episode ID]    # from a recording (`lgr record`)

Each sheet is one PNG: the views in heading order, 4 by 2, every detection boxed and labelled
with its score, and under each view its rank, the room the ranker put it in and its
reciprocal-rank score; the best view is framed in green. Views, detections and the map (which
carries the ranking) are paired by (episode, viewpoint).
"""

from __future__ import annotations

import argparse
import io
import sys
import zlib
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from lgr_common.messages import DetectionsMessage, MapState, ViewpointRanking, ViewsMessage

CAPTION_H, HEADER_H, COLUMNS = 34, 26, 4
BEST = (0, 170, 0)


def _colour(label: str) -> tuple[int, int, int]:
    h = zlib.crc32(label.encode())
    return (64 + h % 160, 64 + (h >> 8) % 160, 64 + (h >> 16) % 160)


def contact_sheet(views: ViewsMessage, detections: DetectionsMessage | None,
                  ranking: ViewpointRanking | None) -> Image.Image:
    font, small = ImageFont.load_default(size=13), ImageFont.load_default(size=11)
    first = views.views[0].intrinsics
    w, h = first.width, first.height
    rows = (len(views.views) + COLUMNS - 1) // COLUMNS
    sheet = Image.new("RGB", (COLUMNS * w, HEADER_H + rows * (h + CAPTION_H)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    rank_of = {v: r for r, v in enumerate(ranking.ranking, 1)} if ranking is not None else {}
    best = ranking.ranking[0] if ranking is not None and ranking.ranking else None
    head = f"{views.episode_id}  viewpoint {views.viewpoint}  at ({views.pose.x:.2f}, {views.pose.z:.2f})"
    if ranking is not None:
        head += f"  ranker: best view {best} (parse {ranking.status}, {ranking.llm_calls} LLM calls)"
    draw.text((4, 5), head, fill=(0, 0, 0), font=font)
    found = {v.index: v.detections for v in detections.views} if detections is not None else {}
    for slot, view in enumerate(sorted(views.views, key=lambda v: v.index)):
        x0, y0 = (slot % COLUMNS) * w, HEADER_H + (slot // COLUMNS) * (h + CAPTION_H)
        image = Image.open(io.BytesIO(view.rgb.data)).convert("RGB")
        sheet.paste(image.resize((w, h)) if image.size != (w, h) else image, (x0, y0))
        for d in found.get(view.index, []):
            bx0, by0, bx1, by1 = d.box
            colour = _colour(d.label)
            draw.rectangle([x0 + bx0, y0 + by0, x0 + bx1 - 1, y0 + by1 - 1], outline=colour, width=2)
            text = f"{d.label} {d.score:.2f}"
            tw = draw.textlength(text, font=small)
            ty = max(y0, y0 + by0 - 13)
            draw.rectangle([x0 + bx0, ty, x0 + bx0 + tw + 4, ty + 13], fill=colour)
            draw.text((x0 + bx0 + 2, ty), text, fill=(255, 255, 255), font=small)
        if view.index == best:
            draw.rectangle([x0, y0, x0 + w - 1, y0 + h - 1], outline=BEST, width=4)
        caption = f"view {view.index} · {view.heading_deg:.0f}°"
        if ranking is not None and view.index < len(ranking.scores):
            room = ranking.rooms[view.index] if view.index < len(ranking.rooms) else "?"
            caption += f" · rank {rank_of.get(view.index, '-')} · {room} · {ranking.scores[view.index]:.3f}"
        draw.text((x0 + 4, y0 + h + 3), caption, fill=BEST if view.index == best else (0, 0, 0), font=font)
        labels = ", ".join(d.label for d in found.get(view.index, [])) or "(nothing detected)"
        draw.text((x0 + 4, y0 + h + 19), labels[:60], fill=(80, 80, 80), font=small)
    return sheet


def sheets_from_recording(path: Path, out: Path, episode: str | None = None) -> list[Path]:
    """One PNG per viewpoint of the recording (of `episode` only, if given)."""
    from lgr_cli.observe.bag import read_bag

    views: dict[tuple[str, str, int], ViewsMessage] = {}
    detections: dict[tuple[str, str, int], DetectionsMessage] = {}
    rankings: dict[tuple[str, str, int], ViewpointRanking] = {}
    for recorded in read_bag(path, ["lgr/*/views", "lgr/*/detections", "lgr/*/map"]):
        m = recorded.message
        if episode is not None and m.episode_id != episode:
            continue
        key = (m.robot_id, m.episode_id, m.viewpoint)
        if isinstance(m, ViewsMessage):
            views[key] = m
        elif isinstance(m, DetectionsMessage):
            detections[key] = m
        elif isinstance(m, MapState) and m.ranking is not None and m.ranking.viewpoint == m.viewpoint:
            rankings[key] = m.ranking
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for key in sorted(views):
        robot, episode_id, viewpoint = key
        target = out / f"{robot}-{episode_id}-vp{viewpoint:03d}.png"
        contact_sheet(views[key], detections.get(key), rankings.get(key)).save(target)
        written.append(target)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr contact-sheet", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", type=Path, help="an MCAP recording (`lgr record`)")
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNGs")
    parser.add_argument("--episode", default=None, help="only this episode id")
    args = parser.parse_args(argv)
    if not args.file.is_file():
        parser.error(f"no such file: {args.file}")
    written = sheets_from_recording(args.file, args.out, args.episode)
    print(f"lgr contact-sheet: {len(written)} PNG in {args.out}", file=sys.stderr)
    return 0 if written else 1
