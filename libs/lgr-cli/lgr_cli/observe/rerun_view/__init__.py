"""What the robot did, in Rerun: the one place where contract messages become Rerun entities.

    view = RerunView(parse_sink("run.rrd"))        # or "web", "spawn", "rerun+http://host:9876/proxy"
    view.observe(key, message)                     # any lgr_common message, with its bus key
    view.ground_truth(robot, episode_id, footprints)   # evaluation only
    view.close()                                   # flush; a file sink merges its recordings

It is fed by a bus tap (`lgr rerun`, started by `lgr up --rerun`; `lgr eval --mode services
--rerun`) or, in `lgr eval --mode inprocess --rerun`, by the in-process stack, which watches what
its services publish on its loopback bus: the same messages, the same entities. Every episode is a recording
of its own (application `lgr`, recording id `{robot}/{episode}`), on the timeline `viewpoint`
(and `sim_time`, the simulator's clock, where a message has it). Entities of a recording:

    /{robot}/world                  3D, metres, Z up; the house's (x, z) on the ground plane
        occupancy                   GridMap: unknown grey, free white, occupied dark (as the PNGs)
        score_map                   GridMap: the fused score map, orange, clear where 0
        frontiers                   Points3D at each frontier's goal, "f{id} #{rank} {score}"
        frontier_cells              Points3D, every frontier cell
        objects                     Points3D: the object memory (the target's type in magenta)
        robot, robot/heading        Points3D (radius of the robot), Arrows3D
        path/driven, path/planned   LineStrips3D (planned: the waypoints of the last move)
        target/ground_truth         LineStrips3D: the target instances' footprints (evaluation)
    /{robot}/views/{i}/rgb          EncodedImage as captured (no re-encoding)
    /{robot}/views/{i}/depth        EncodedDepthImage (16-bit PNG, millimetres)
    /{robot}/views/{i}/detections   Boxes2D "label score"
    /{robot}/views/{i}/instances    SegmentationImage: the view's instance masks, where it has them
    /{robot}/views/{i}/ranker       TextDocument: rank, room, score, objects of that view
    /{robot}/ranking                TextDocument: the viewpoint's ranking as a table
    /{robot}/episode                TextDocument: target, policy, how it ended
    /{robot}/metrics/*              Scalars: frontiers, objects, path length, ranker calls

Masks: detections carry boxes only (no masks on the wire); where the views carry a simulator's
instance masks they are drawn (`views/{i}/instances`, labelled by object type). The target and
the planned path are not published on the bus (they travel in queries): a bus tap shows them
when the evaluator tells it (`lgr eval --rerun`), a live `lgr rerun` does not.

Nothing here slows what it watches: `observe` only queues, and the view's own thread does the
Rerun work. A live sink whose viewer is not running (the SDK then blocks seconds in connect and
disconnect) drops what does not fit its queue, counted; a file sink keeps everything.

A package, by concern: `entities` (messages as entities), `layout` (the blueprint), `episode`
(one episode's recording), `view` (`RerunView`: the queue and its worker thread), `sinks`
(`parse_sink`, the viewer's command), `cli` (`lgr rerun`).
"""

from lgr_cli.observe.rerun_view.cli import main
from lgr_cli.observe.rerun_view.sinks import Sink, parse_sink, rerun_cli
from lgr_cli.observe.rerun_view.view import RerunView

__all__ = ["RerunView", "Sink", "main", "parse_sink", "rerun_cli"]
