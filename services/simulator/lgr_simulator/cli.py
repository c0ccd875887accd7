"""`lgr simulator` runs the service; `lgr house check|generate|views|coverage|stats` work on house files."""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

from lgr_common.errors import HouseError
from lgr_common.messages import HouseRef
from lgr_common.service import serve

from lgr_simulator import __version__
from lgr_simulator.config import RenderConfig, SimulatorConfig
from lgr_simulator.groundtruth import GroundTruth
from lgr_simulator.house import parse_house, read_house_json


def main(argv: list[str] | None = None) -> None:
    """`lgr simulator`: run the simulator service (configured by LGR_* variables)."""
    parser = argparse.ArgumentParser(prog="lgr simulator", description=main.__doc__)
    parser.parse_args(argv)
    from lgr_simulator.service import main as service_main
    from lgr_simulator.settings import SimulatorSettings

    serve("simulator", SimulatorSettings.load(), service_main, __version__)


def house_main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr house", description="Check, generate and view ProcTHOR houses.")
    commands = parser.add_subparsers(dest="command", required=True)
    check = commands.add_parser("check", help="validate a house and print rooms, objects and navigable area")
    check.add_argument("file", type=Path)
    generate = commands.add_parser("generate", help="write a procedural house built from real statistics")
    generate.add_argument("--seed", type=int, required=True)
    generate.add_argument("--out", type=Path, required=True)
    generate.add_argument("--layout", choices=["default", "branching"], default="default",
                          help="default: 3 to 8 rooms on a slicing plan; branching: 6 to 12 rooms round a hub "
                               "(a hallway or a living room with at least 3 doors), 2+ bedrooms and bathrooms")
    stats = commands.add_parser("stats", help="rooms, hub degree and the strata of seeded episodes (issue 32)")
    stats.add_argument("files", type=Path, nargs="+")
    stats.add_argument("--episodes", type=int, default=50, help="episodes per house (GroundTruth.episodes)")
    stats.add_argument("--seed", type=int, default=0)
    views = commands.add_parser("views", help="write the 8 views from a point: RGB PNG, depth as 16-bit PNG "
                                              "millimetres (0 = no return), instance ids as 16-bit PNG")
    views.add_argument("file", type=Path)
    views.add_argument("--x", type=float, required=True)
    views.add_argument("--z", type=float, required=True)
    views.add_argument("--out", type=Path, required=True)
    views.add_argument("--renderer", choices=["auto", "egl", "tiny"], default="auto")
    views.add_argument("--boxes", action="store_true", help="draw every object as its box (no meshes)")
    views.add_argument("--sheet", type=Path, help="also write the 8 views as one labelled contact sheet (PNG): "
                                                  "RGB, with depth and instance ids below")
    coverage = commands.add_parser("coverage", help="share of object instances and of target instances drawn as "
                                                    "meshes (the others are boxes)")
    coverage.add_argument("files", type=Path, nargs="+")
    args = parser.parse_args(argv)
    try:
        if args.command == "check":
            return _check(args.file)
        if args.command == "generate":
            return _generate(args.seed, args.out, args.layout)
        if args.command == "stats":
            return _stats(args.files, args.episodes, args.seed)
        if args.command == "coverage":
            return _coverage(args.files)
        return _views(args.file, args.x, args.z, args.out, args.renderer, not args.boxes, args.sheet)
    except HouseError as exc:
        print(f"lgr house {args.command}: {exc}", file=sys.stderr)
        return 2


def house_problems(data: dict, house_id: str, file: str | None = None) -> tuple[list[str], GroundTruth]:
    """What `lgr house check` finds wrong with a house JSON (an empty list: nothing) and its
    ground truth; raises HouseError for a house that does not parse. `lgr eval --houses-from`
    skips the houses this rejects."""
    house = parse_house(data, house_id, file)
    truth = GroundTruth(house, SimulatorConfig())
    problems = [f"room {room.id} ({room.room_type}) is not reachable from the largest navigable region"
                for room in truth.unreachable_rooms()]
    return problems, truth


def _check(file: Path) -> int:
    problems, truth = house_problems(read_house_json(file), file.stem, str(file))
    house, config = truth.house, truth.config
    print(f"house {house.house_id} ({file})")
    print(f"rooms: {len(house.rooms)}")
    for room in house.rooms:
        print(f"  {room.id:<12} {room.room_type:<12} {room.area_m2:6.1f} m2")
    standing = sum(1 for o in house.objects if o.parent == 0)
    print(f"objects: {len(house.objects)} ({standing} on floors and walls, {len(house.objects) - standing} on receptacles)")
    for object_type, count in sorted(Counter(o.object_type for o in house.objects).items()):
        print(f"  {object_type:<18} {count}")
    print(f"navigable area: {truth.navigable_area_m2:.1f} m2 (robot radius {config.robot_radius_m} m, "
          f"{config.grid_resolution_m * 100:g} cm grid)")
    print(f"targets: {', '.join(truth.target_types()) or 'none'}")
    for problem in problems:
        print(f"problem: {problem}")
    if not problems:
        print("all rooms reachable")
    return 1 if problems else 0


def _generate(seed: int, out: Path, layout: str = "default") -> int:
    from lgr_simulator.generator import generate_house

    text = generate_house(seed, layout)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    house = json.loads(text)
    rooms = Counter(r["roomType"] for r in house["rooms"])
    print(f"wrote {out}: {len(house['rooms'])} rooms ({', '.join(f'{n} {t}' for t, n in sorted(rooms.items()))}), "
          f"{len(house['objects'])} floor and wall objects")
    return 0


def _stats(files: list[Path], episodes: int, seed: int) -> int:
    """Per house and over all: rooms, bedrooms, bathrooms, the hub and how many rooms it opens
    onto, and the strata of `episodes` seeded episodes (lgr_simulator.strata)."""
    from lgr_simulator.strata import classify_episode, house_shape, summarize

    shapes, strata = [], []
    print(f"{'house':<28} rooms  bed bath  hub degree  start_room no_decision decision next_room wrong_branches")
    for file in files:
        house = parse_house(read_house_json(file), file.stem, str(file))
        truth = GroundTruth(house, SimulatorConfig())
        shape = house_shape(truth)
        mine = [classify_episode(truth, e) for e in truth.episodes(file.stem, episodes, seed)]
        shapes.append(shape)
        strata += mine
        s = summarize(mine)
        print(f"{file.stem:<28} {shape.rooms:>5} {shape.bedrooms:>4} {shape.bathrooms:>4}  {shape.hub_type:<10} {shape.hub_degree:>2}"
              f"  {s['start_room']:>10.1%} {s['no_decision']:>11.1%} {s['decision']:>8.1%} {s['next_room']:>9.1%}"
              f" {s['wrong_branches']:>14.2f}")
    s = summarize(strata)
    rooms, beds, baths, degree = (sum(getattr(x, k) for x in shapes) / len(shapes)
                                  for k in ("rooms", "bedrooms", "bathrooms", "hub_degree"))
    print(f"{f'mean of {len(shapes)} houses':<28} {rooms:>5.1f} {beds:>4.1f} {baths:>4.1f}  {'':<10} {degree:>2.1f}"
          f"  {s['start_room']:>10.1%} {s['no_decision']:>11.1%} {s['decision']:>8.1%} {s['next_room']:>9.1%}"
          f" {s['wrong_branches']:>14.2f}")
    print(f"{len(strata)} episodes (seed {seed}); hub: the room with the most rooms it opens onto")
    return 0


def _coverage(files: list[Path]) -> int:
    from lgr_common.vocabulary import TARGET_TYPES

    from lgr_simulator import meshes

    library = meshes.library()
    total = Counter()
    for file in files:
        house = parse_house(read_house_json(file), file.stem, str(file))
        counts = meshes.coverage(house.objects, library, house.digest, TARGET_TYPES)
        total.update(counts)
        print(f"{file.stem:<28} meshes {counts['meshes']:>4}/{counts['instances']:<4} "
              f"targets {counts['target_meshes']:>3}/{counts['targets']}")
    share = total["meshes"] / max(total["instances"], 1)
    target_share = total["target_meshes"] / max(total["targets"], 1)
    print(f"total: {total['meshes']}/{total['instances']} instances drawn as meshes ({share:.1%}), "
          f"{total['target_meshes']}/{total['targets']} target instances ({target_share:.1%}) "
          f"over {len(files)} houses")
    return 0


def _views(file: Path, x: float, z: float, out: Path, renderer: str, use_meshes: bool = True,
           sheet: Path | None = None) -> int:
    from lgr_simulator.simulator import Simulator

    render = RenderConfig(renderer=renderer, meshes=use_meshes)  # type: ignore[arg-type]
    simulator = Simulator("cli", SimulatorConfig(render=render))
    try:
        simulator.load_house(HouseRef(house_id=file.stem, path=str(file)))
        if not simulator.ground_truth.plan.is_free(x, z):
            print(f"note: the robot could not stand at ({x}, {z}); rendering from there anyway", file=sys.stderr)
        message = simulator.views_at(x, z)
        used = simulator.renderer
    finally:
        simulator.close()
    out.mkdir(parents=True, exist_ok=True)
    index = []
    for view in message.views:
        stem = f"view{view.index}_h{int(view.heading_deg):03d}"
        for kind, image in (("rgb", view.rgb), ("depth", view.depth), ("instances", view.instances)):
            (out / f"{stem}_{kind}.{image.format if kind == 'rgb' else 'png'}").write_bytes(image.data)
        index.append({"index": view.index, "heading_deg": view.heading_deg, "files": stem,
                      "intrinsics": view.intrinsics.model_dump(), "camera_to_world": view.camera_to_world,
                      "instance_labels": {str(k): v for k, v in view.instance_labels.items()}})
    (out / "views.json").write_text(json.dumps({"house": str(file), "x": x, "z": z, "renderer": used,
                                                "views": index}, indent=1), encoding="utf-8")
    print(f"wrote {len(index)} views from ({x}, {z}) to {out} (renderer {used})")
    if sheet is not None:
        from lgr_simulator.sheet import contact_sheet

        sheet.parent.mkdir(parents=True, exist_ok=True)
        contact_sheet(message, f"{file.stem} at ({x:g}, {z:g}), renderer {used}, "
                               f"{'meshes' if use_meshes else 'boxes'}").save(sheet)
        print(f"wrote the contact sheet {sheet}")
    return 0
