"""Every wire message of DESIGN §5 as a versioned pydantic v2 model."""

from lgr_common.messages.base import Blob, EncodedArray, EncodedImage, Message, Model
from lgr_common.messages.commands import (
    CaptureCommand,
    CaptureResult,
    EpisodeSpec,
    EpisodesQuery,
    EpisodesResult,
    HouseRef,
    JudgeQuery,
    JudgeResult,
    MoveCommand,
    MoveResult,
    ResetCommand,
    ResetResult,
    Result,
)
from lgr_common.messages.detections import Detection, DetectionsMessage, ViewDetections
from lgr_common.messages.health import Health
from lgr_common.messages.mapping import (
    CellState,
    Frontier,
    FrontierFeedback,
    GridInfo,
    MapState,
    ObjectInstance,
    SnapshotQuery,
    ViewpointRanking,
)
from lgr_common.messages.memory import (
    AbsenceReport,
    FoundBy,
    Qom,
    QomQuery,
    RecallQuery,
    RecallResult,
    RememberedObject,
    RememberedView,
)
from lgr_common.messages.navigation import NavigateCommand, NavigateResult
from lgr_common.messages.ranking import (
    MAX_CANDIDATES,
    PAPER_ROOM_CATEGORIES,
    ParseInfo,
    RankCandidate,
    RankRequest,
    RankResponse,
    knowledge_distribution,
    rank_distribution,
    reciprocal_rank,
    reciprocal_scores,
)
from lgr_common.messages.sensing import Intrinsics, PoseMessage, RobotPose, View, ViewsMessage

__all__ = [
    "Blob", "EncodedArray", "EncodedImage", "Message", "Model",
    "CaptureCommand", "CaptureResult", "EpisodeSpec", "EpisodesQuery", "EpisodesResult", "HouseRef",
    "JudgeQuery", "JudgeResult", "MoveCommand", "MoveResult", "ResetCommand", "ResetResult", "Result",
    "Detection", "DetectionsMessage", "ViewDetections", "Health",
    "CellState", "Frontier", "FrontierFeedback", "GridInfo", "MapState", "ObjectInstance", "SnapshotQuery",
    "ViewpointRanking",
    "MAX_CANDIDATES", "PAPER_ROOM_CATEGORIES", "ParseInfo", "RankCandidate", "RankRequest", "RankResponse",
    "knowledge_distribution",
    "rank_distribution",
    "reciprocal_rank",
    "reciprocal_scores",
    "AbsenceReport", "FoundBy", "Qom", "QomQuery", "RecallQuery", "RecallResult", "RememberedObject", "RememberedView",
    "NavigateCommand", "NavigateResult",
    "Intrinsics", "PoseMessage", "RobotPose", "View", "ViewsMessage",
]
