from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SearchOrder(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SEARCH_ORDER_UNSPECIFIED: _ClassVar[SearchOrder]
    SEARCH_ORDER_LEFT_TO_RIGHT: _ClassVar[SearchOrder]
    SEARCH_ORDER_HIGHLIGHTS_FIRST: _ClassVar[SearchOrder]

class BeatAdjustment(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    BEAT_ADJUSTMENT_UNSPECIFIED: _ClassVar[BeatAdjustment]
    BEAT_ADJUSTMENT_SHIFT_HALF_BEAT: _ClassVar[BeatAdjustment]
    BEAT_ADJUSTMENT_DOUBLE_TEMPO: _ClassVar[BeatAdjustment]
    BEAT_ADJUSTMENT_HALVE_TEMPO: _ClassVar[BeatAdjustment]
    BEAT_ADJUSTMENT_REPLACE: _ClassVar[BeatAdjustment]

class JobKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    JOB_KIND_UNSPECIFIED: _ClassVar[JobKind]
    JOB_KIND_VOCABULARY: _ClassVar[JobKind]
    JOB_KIND_DISCOVERY: _ClassVar[JobKind]
    JOB_KIND_DANCE_POLICY: _ClassVar[JobKind]
    JOB_KIND_GAIT: _ClassVar[JobKind]

class DiscoveryMethod(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    DISCOVERY_METHOD_UNSPECIFIED: _ClassVar[DiscoveryMethod]
    DISCOVERY_METHOD_GAN: _ClassVar[DiscoveryMethod]
    DISCOVERY_METHOD_RANDOM: _ClassVar[DiscoveryMethod]

class JobState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    JOB_STATE_UNSPECIFIED: _ClassVar[JobState]
    JOB_STATE_QUEUED: _ClassVar[JobState]
    JOB_STATE_RUNNING: _ClassVar[JobState]
    JOB_STATE_SUCCEEDED: _ClassVar[JobState]
    JOB_STATE_FAILED: _ClassVar[JobState]
    JOB_STATE_CANCELLED: _ClassVar[JobState]
    JOB_STATE_INTERRUPTED: _ClassVar[JobState]
SEARCH_ORDER_UNSPECIFIED: SearchOrder
SEARCH_ORDER_LEFT_TO_RIGHT: SearchOrder
SEARCH_ORDER_HIGHLIGHTS_FIRST: SearchOrder
BEAT_ADJUSTMENT_UNSPECIFIED: BeatAdjustment
BEAT_ADJUSTMENT_SHIFT_HALF_BEAT: BeatAdjustment
BEAT_ADJUSTMENT_DOUBLE_TEMPO: BeatAdjustment
BEAT_ADJUSTMENT_HALVE_TEMPO: BeatAdjustment
BEAT_ADJUSTMENT_REPLACE: BeatAdjustment
JOB_KIND_UNSPECIFIED: JobKind
JOB_KIND_VOCABULARY: JobKind
JOB_KIND_DISCOVERY: JobKind
JOB_KIND_DANCE_POLICY: JobKind
JOB_KIND_GAIT: JobKind
DISCOVERY_METHOD_UNSPECIFIED: DiscoveryMethod
DISCOVERY_METHOD_GAN: DiscoveryMethod
DISCOVERY_METHOD_RANDOM: DiscoveryMethod
JOB_STATE_UNSPECIFIED: JobState
JOB_STATE_QUEUED: JobState
JOB_STATE_RUNNING: JobState
JOB_STATE_SUCCEEDED: JobState
JOB_STATE_FAILED: JobState
JOB_STATE_CANCELLED: JobState
JOB_STATE_INTERRUPTED: JobState

class GetServerInfoRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ServerInfo(_message.Message):
    __slots__ = ("version", "api", "workers", "controllers", "fps")
    VERSION_FIELD_NUMBER: _ClassVar[int]
    API_FIELD_NUMBER: _ClassVar[int]
    WORKERS_FIELD_NUMBER: _ClassVar[int]
    CONTROLLERS_FIELD_NUMBER: _ClassVar[int]
    FPS_FIELD_NUMBER: _ClassVar[int]
    version: str
    api: str
    workers: int
    controllers: _containers.RepeatedScalarFieldContainer[str]
    fps: float
    def __init__(self, version: _Optional[str] = ..., api: _Optional[str] = ..., workers: _Optional[int] = ..., controllers: _Optional[_Iterable[str]] = ..., fps: _Optional[float] = ...) -> None: ...

class DeleteCharacterRequest(_message.Message):
    __slots__ = ("name",)
    NAME_FIELD_NUMBER: _ClassVar[int]
    name: str
    def __init__(self, name: _Optional[str] = ...) -> None: ...

class Deleted(_message.Message):
    __slots__ = ("id", "freed_bytes")
    ID_FIELD_NUMBER: _ClassVar[int]
    FREED_BYTES_FIELD_NUMBER: _ClassVar[int]
    id: str
    freed_bytes: int
    def __init__(self, id: _Optional[str] = ..., freed_bytes: _Optional[int] = ...) -> None: ...

class ListCharactersRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListCharactersResponse(_message.Message):
    __slots__ = ("characters",)
    CHARACTERS_FIELD_NUMBER: _ClassVar[int]
    characters: _containers.RepeatedCompositeFieldContainer[CharacterInfo]
    def __init__(self, characters: _Optional[_Iterable[_Union[CharacterInfo, _Mapping]]] = ...) -> None: ...

class DescribeCharacterRequest(_message.Message):
    __slots__ = ("name",)
    NAME_FIELD_NUMBER: _ClassVar[int]
    name: str
    def __init__(self, name: _Optional[str] = ...) -> None: ...

class UploadCharacterRequest(_message.Message):
    __slots__ = ("filename", "data", "sidecar")
    FILENAME_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    SIDECAR_FIELD_NUMBER: _ClassVar[int]
    filename: str
    data: bytes
    sidecar: bytes
    def __init__(self, filename: _Optional[str] = ..., data: _Optional[bytes] = ..., sidecar: _Optional[bytes] = ...) -> None: ...

class Range(_message.Message):
    __slots__ = ("low", "high")
    LOW_FIELD_NUMBER: _ClassVar[int]
    HIGH_FIELD_NUMBER: _ClassVar[int]
    low: float
    high: float
    def __init__(self, low: _Optional[float] = ..., high: _Optional[float] = ...) -> None: ...

class Dof(_message.Message):
    __slots__ = ("name", "joint", "limit", "babble_angle", "babble_velocity")
    NAME_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    LIMIT_FIELD_NUMBER: _ClassVar[int]
    BABBLE_ANGLE_FIELD_NUMBER: _ClassVar[int]
    BABBLE_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    name: str
    joint: str
    limit: Range
    babble_angle: Range
    babble_velocity: Range
    def __init__(self, name: _Optional[str] = ..., joint: _Optional[str] = ..., limit: _Optional[_Union[Range, _Mapping]] = ..., babble_angle: _Optional[_Union[Range, _Mapping]] = ..., babble_velocity: _Optional[_Union[Range, _Mapping]] = ...) -> None: ...

class CharacterInfo(_message.Message):
    __slots__ = ("name", "description", "links", "joints", "dofs", "total_mass", "vocabulary_ready", "id", "builtin", "warnings")
    NAME_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTION_FIELD_NUMBER: _ClassVar[int]
    LINKS_FIELD_NUMBER: _ClassVar[int]
    JOINTS_FIELD_NUMBER: _ClassVar[int]
    DOFS_FIELD_NUMBER: _ClassVar[int]
    TOTAL_MASS_FIELD_NUMBER: _ClassVar[int]
    VOCABULARY_READY_FIELD_NUMBER: _ClassVar[int]
    ID_FIELD_NUMBER: _ClassVar[int]
    BUILTIN_FIELD_NUMBER: _ClassVar[int]
    WARNINGS_FIELD_NUMBER: _ClassVar[int]
    name: str
    description: str
    links: _containers.RepeatedScalarFieldContainer[str]
    joints: _containers.RepeatedScalarFieldContainer[str]
    dofs: _containers.RepeatedCompositeFieldContainer[Dof]
    total_mass: float
    vocabulary_ready: bool
    id: str
    builtin: bool
    warnings: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, name: _Optional[str] = ..., description: _Optional[str] = ..., links: _Optional[_Iterable[str]] = ..., joints: _Optional[_Iterable[str]] = ..., dofs: _Optional[_Iterable[_Union[Dof, _Mapping]]] = ..., total_mass: _Optional[float] = ..., vocabulary_ready: _Optional[bool] = ..., id: _Optional[str] = ..., builtin: _Optional[bool] = ..., warnings: _Optional[_Iterable[str]] = ...) -> None: ...

class DeleteSongRequest(_message.Message):
    __slots__ = ("song_id",)
    SONG_ID_FIELD_NUMBER: _ClassVar[int]
    song_id: str
    def __init__(self, song_id: _Optional[str] = ...) -> None: ...

class UploadHeader(_message.Message):
    __slots__ = ("filename", "size")
    FILENAME_FIELD_NUMBER: _ClassVar[int]
    SIZE_FIELD_NUMBER: _ClassVar[int]
    filename: str
    size: int
    def __init__(self, filename: _Optional[str] = ..., size: _Optional[int] = ...) -> None: ...

class UploadSongRequest(_message.Message):
    __slots__ = ("header", "chunk")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    CHUNK_FIELD_NUMBER: _ClassVar[int]
    header: UploadHeader
    chunk: bytes
    def __init__(self, header: _Optional[_Union[UploadHeader, _Mapping]] = ..., chunk: _Optional[bytes] = ...) -> None: ...

class Song(_message.Message):
    __slots__ = ("id", "filename", "size", "sha256")
    ID_FIELD_NUMBER: _ClassVar[int]
    FILENAME_FIELD_NUMBER: _ClassVar[int]
    SIZE_FIELD_NUMBER: _ClassVar[int]
    SHA256_FIELD_NUMBER: _ClassVar[int]
    id: str
    filename: str
    size: int
    sha256: str
    def __init__(self, id: _Optional[str] = ..., filename: _Optional[str] = ..., size: _Optional[int] = ..., sha256: _Optional[str] = ...) -> None: ...

class AnalyzeSongRequest(_message.Message):
    __slots__ = ("song_id",)
    SONG_ID_FIELD_NUMBER: _ClassVar[int]
    song_id: str
    def __init__(self, song_id: _Optional[str] = ...) -> None: ...

class EightCount(_message.Message):
    __slots__ = ("start", "end", "segment")
    START_FIELD_NUMBER: _ClassVar[int]
    END_FIELD_NUMBER: _ClassVar[int]
    SEGMENT_FIELD_NUMBER: _ClassVar[int]
    start: float
    end: float
    segment: int
    def __init__(self, start: _Optional[float] = ..., end: _Optional[float] = ..., segment: _Optional[int] = ...) -> None: ...

class Analysis(_message.Message):
    __slots__ = ("song_id", "duration", "tempo", "beats", "eight_counts", "melody_line", "segments", "json")
    SONG_ID_FIELD_NUMBER: _ClassVar[int]
    DURATION_FIELD_NUMBER: _ClassVar[int]
    TEMPO_FIELD_NUMBER: _ClassVar[int]
    BEATS_FIELD_NUMBER: _ClassVar[int]
    EIGHT_COUNTS_FIELD_NUMBER: _ClassVar[int]
    MELODY_LINE_FIELD_NUMBER: _ClassVar[int]
    SEGMENTS_FIELD_NUMBER: _ClassVar[int]
    JSON_FIELD_NUMBER: _ClassVar[int]
    song_id: str
    duration: float
    tempo: float
    beats: _containers.RepeatedScalarFieldContainer[float]
    eight_counts: _containers.RepeatedCompositeFieldContainer[EightCount]
    melody_line: _containers.RepeatedScalarFieldContainer[float]
    segments: _containers.RepeatedScalarFieldContainer[int]
    json: str
    def __init__(self, song_id: _Optional[str] = ..., duration: _Optional[float] = ..., tempo: _Optional[float] = ..., beats: _Optional[_Iterable[float]] = ..., eight_counts: _Optional[_Iterable[_Union[EightCount, _Mapping]]] = ..., melody_line: _Optional[_Iterable[float]] = ..., segments: _Optional[_Iterable[int]] = ..., json: _Optional[str] = ...) -> None: ...

class LearnedWeightsRequest(_message.Message):
    __slots__ = ("user", "project")
    USER_FIELD_NUMBER: _ClassVar[int]
    PROJECT_FIELD_NUMBER: _ClassVar[int]
    user: str
    project: str
    def __init__(self, user: _Optional[str] = ..., project: _Optional[str] = ...) -> None: ...

class LearnedWeights(_message.Message):
    __slots__ = ("user", "project", "weights", "default_weights", "preferences", "liked_transitions")
    class WeightsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class DefaultWeightsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    USER_FIELD_NUMBER: _ClassVar[int]
    PROJECT_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    DEFAULT_WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    PREFERENCES_FIELD_NUMBER: _ClassVar[int]
    LIKED_TRANSITIONS_FIELD_NUMBER: _ClassVar[int]
    user: str
    project: str
    weights: _containers.ScalarMap[str, float]
    default_weights: _containers.ScalarMap[str, float]
    preferences: int
    liked_transitions: int
    def __init__(self, user: _Optional[str] = ..., project: _Optional[str] = ..., weights: _Optional[_Mapping[str, float]] = ..., default_weights: _Optional[_Mapping[str, float]] = ..., preferences: _Optional[int] = ..., liked_transitions: _Optional[int] = ...) -> None: ...

class AdjustBeatsRequest(_message.Message):
    __slots__ = ("choreography_id", "version", "adjustment", "beats")
    CHOREOGRAPHY_ID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    ADJUSTMENT_FIELD_NUMBER: _ClassVar[int]
    BEATS_FIELD_NUMBER: _ClassVar[int]
    choreography_id: str
    version: int
    adjustment: BeatAdjustment
    beats: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, choreography_id: _Optional[str] = ..., version: _Optional[int] = ..., adjustment: _Optional[_Union[BeatAdjustment, str]] = ..., beats: _Optional[_Iterable[float]] = ...) -> None: ...

class RecommendRequest(_message.Message):
    __slots__ = ("song_id", "character", "beam_width", "seed", "user", "project", "order", "energy")
    SONG_ID_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_FIELD_NUMBER: _ClassVar[int]
    BEAM_WIDTH_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    USER_FIELD_NUMBER: _ClassVar[int]
    PROJECT_FIELD_NUMBER: _ClassVar[int]
    ORDER_FIELD_NUMBER: _ClassVar[int]
    ENERGY_FIELD_NUMBER: _ClassVar[int]
    song_id: str
    character: str
    beam_width: int
    seed: int
    user: str
    project: str
    order: SearchOrder
    energy: str
    def __init__(self, song_id: _Optional[str] = ..., character: _Optional[str] = ..., beam_width: _Optional[int] = ..., seed: _Optional[int] = ..., user: _Optional[str] = ..., project: _Optional[str] = ..., order: _Optional[_Union[SearchOrder, str]] = ..., energy: _Optional[str] = ...) -> None: ...

class GetChoreographyRequest(_message.Message):
    __slots__ = ("choreography_id",)
    CHOREOGRAPHY_ID_FIELD_NUMBER: _ClassVar[int]
    choreography_id: str
    def __init__(self, choreography_id: _Optional[str] = ...) -> None: ...

class EditRequest(_message.Message):
    __slots__ = ("choreography_id", "version")
    CHOREOGRAPHY_ID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    choreography_id: str
    version: int
    def __init__(self, choreography_id: _Optional[str] = ..., version: _Optional[int] = ...) -> None: ...

class SetMoveRequest(_message.Message):
    __slots__ = ("choreography_id", "version", "count", "move")
    CHOREOGRAPHY_ID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    MOVE_FIELD_NUMBER: _ClassVar[int]
    choreography_id: str
    version: int
    count: int
    move: int
    def __init__(self, choreography_id: _Optional[str] = ..., version: _Optional[int] = ..., count: _Optional[int] = ..., move: _Optional[int] = ...) -> None: ...

class LockRequest(_message.Message):
    __slots__ = ("choreography_id", "version", "count")
    CHOREOGRAPHY_ID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    choreography_id: str
    version: int
    count: int
    def __init__(self, choreography_id: _Optional[str] = ..., version: _Optional[int] = ..., count: _Optional[int] = ...) -> None: ...

class AlternativesRequest(_message.Message):
    __slots__ = ("choreography_id", "count", "top")
    CHOREOGRAPHY_ID_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    TOP_FIELD_NUMBER: _ClassVar[int]
    choreography_id: str
    count: int
    top: int
    def __init__(self, choreography_id: _Optional[str] = ..., count: _Optional[int] = ..., top: _Optional[int] = ...) -> None: ...

class Choice(_message.Message):
    __slots__ = ("move", "score", "terms")
    class TermsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    MOVE_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    TERMS_FIELD_NUMBER: _ClassVar[int]
    move: int
    score: float
    terms: _containers.ScalarMap[str, float]
    def __init__(self, move: _Optional[int] = ..., score: _Optional[float] = ..., terms: _Optional[_Mapping[str, float]] = ...) -> None: ...

class AlternativesResponse(_message.Message):
    __slots__ = ("version", "alternatives")
    VERSION_FIELD_NUMBER: _ClassVar[int]
    ALTERNATIVES_FIELD_NUMBER: _ClassVar[int]
    version: int
    alternatives: _containers.RepeatedCompositeFieldContainer[Choice]
    def __init__(self, version: _Optional[int] = ..., alternatives: _Optional[_Iterable[_Union[Choice, _Mapping]]] = ...) -> None: ...

class Choreography(_message.Message):
    __slots__ = ("id", "song_id", "character", "version", "moves", "locked", "choices", "total_score", "vocabulary_size", "can_undo", "can_redo", "beats", "count_starts", "beat_source", "user", "project", "energy")
    ID_FIELD_NUMBER: _ClassVar[int]
    SONG_ID_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    MOVES_FIELD_NUMBER: _ClassVar[int]
    LOCKED_FIELD_NUMBER: _ClassVar[int]
    CHOICES_FIELD_NUMBER: _ClassVar[int]
    TOTAL_SCORE_FIELD_NUMBER: _ClassVar[int]
    VOCABULARY_SIZE_FIELD_NUMBER: _ClassVar[int]
    CAN_UNDO_FIELD_NUMBER: _ClassVar[int]
    CAN_REDO_FIELD_NUMBER: _ClassVar[int]
    BEATS_FIELD_NUMBER: _ClassVar[int]
    COUNT_STARTS_FIELD_NUMBER: _ClassVar[int]
    BEAT_SOURCE_FIELD_NUMBER: _ClassVar[int]
    USER_FIELD_NUMBER: _ClassVar[int]
    PROJECT_FIELD_NUMBER: _ClassVar[int]
    ENERGY_FIELD_NUMBER: _ClassVar[int]
    id: str
    song_id: str
    character: str
    version: int
    moves: _containers.RepeatedScalarFieldContainer[int]
    locked: _containers.RepeatedScalarFieldContainer[int]
    choices: _containers.RepeatedCompositeFieldContainer[Choice]
    total_score: float
    vocabulary_size: int
    can_undo: bool
    can_redo: bool
    beats: _containers.RepeatedScalarFieldContainer[float]
    count_starts: _containers.RepeatedScalarFieldContainer[float]
    beat_source: str
    user: str
    project: str
    energy: str
    def __init__(self, id: _Optional[str] = ..., song_id: _Optional[str] = ..., character: _Optional[str] = ..., version: _Optional[int] = ..., moves: _Optional[_Iterable[int]] = ..., locked: _Optional[_Iterable[int]] = ..., choices: _Optional[_Iterable[_Union[Choice, _Mapping]]] = ..., total_score: _Optional[float] = ..., vocabulary_size: _Optional[int] = ..., can_undo: _Optional[bool] = ..., can_redo: _Optional[bool] = ..., beats: _Optional[_Iterable[float]] = ..., count_starts: _Optional[_Iterable[float]] = ..., beat_source: _Optional[str] = ..., user: _Optional[str] = ..., project: _Optional[str] = ..., energy: _Optional[str] = ...) -> None: ...

class PerformRequest(_message.Message):
    __slots__ = ("choreography_id", "version", "fps", "controller", "fall_retries")
    CHOREOGRAPHY_ID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    FPS_FIELD_NUMBER: _ClassVar[int]
    CONTROLLER_FIELD_NUMBER: _ClassVar[int]
    FALL_RETRIES_FIELD_NUMBER: _ClassVar[int]
    choreography_id: str
    version: int
    fps: float
    controller: str
    fall_retries: int
    def __init__(self, choreography_id: _Optional[str] = ..., version: _Optional[int] = ..., fps: _Optional[float] = ..., controller: _Optional[str] = ..., fall_retries: _Optional[int] = ...) -> None: ...

class PerformProgress(_message.Message):
    __slots__ = ("stage", "done", "total")
    STAGE_FIELD_NUMBER: _ClassVar[int]
    DONE_FIELD_NUMBER: _ClassVar[int]
    TOTAL_FIELD_NUMBER: _ClassVar[int]
    stage: str
    done: float
    total: float
    def __init__(self, stage: _Optional[str] = ..., done: _Optional[float] = ..., total: _Optional[float] = ...) -> None: ...

class PerformResponse(_message.Message):
    __slots__ = ("usda_chunk", "report_json", "progress")
    USDA_CHUNK_FIELD_NUMBER: _ClassVar[int]
    REPORT_JSON_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    usda_chunk: bytes
    report_json: str
    progress: PerformProgress
    def __init__(self, usda_chunk: _Optional[bytes] = ..., report_json: _Optional[str] = ..., progress: _Optional[_Union[PerformProgress, _Mapping]] = ...) -> None: ...

class ClipResponse(_message.Message):
    __slots__ = ("usda_chunk", "report_json")
    USDA_CHUNK_FIELD_NUMBER: _ClassVar[int]
    REPORT_JSON_FIELD_NUMBER: _ClassVar[int]
    usda_chunk: bytes
    report_json: str
    def __init__(self, usda_chunk: _Optional[bytes] = ..., report_json: _Optional[str] = ...) -> None: ...

class StartJobRequest(_message.Message):
    __slots__ = ("kind", "character", "method", "count", "budget", "seed", "steps", "checkpoint_every", "validation_episodes", "validation_beats", "validation_moves", "balance_guard", "balance_reflex", "energy", "speed", "coactivations", "top_k", "random_k", "selection_seed", "joint_space", "seconds", "preferred_axis", "residual", "auto_k", "sparsity", "alternate", "alternation_weight", "clock_hz", "pattern", "max_joint_velocity", "start_from", "velocity_tolerance")
    KIND_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    BUDGET_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    CHECKPOINT_EVERY_FIELD_NUMBER: _ClassVar[int]
    VALIDATION_EPISODES_FIELD_NUMBER: _ClassVar[int]
    VALIDATION_BEATS_FIELD_NUMBER: _ClassVar[int]
    VALIDATION_MOVES_FIELD_NUMBER: _ClassVar[int]
    BALANCE_GUARD_FIELD_NUMBER: _ClassVar[int]
    BALANCE_REFLEX_FIELD_NUMBER: _ClassVar[int]
    ENERGY_FIELD_NUMBER: _ClassVar[int]
    SPEED_FIELD_NUMBER: _ClassVar[int]
    COACTIVATIONS_FIELD_NUMBER: _ClassVar[int]
    TOP_K_FIELD_NUMBER: _ClassVar[int]
    RANDOM_K_FIELD_NUMBER: _ClassVar[int]
    SELECTION_SEED_FIELD_NUMBER: _ClassVar[int]
    JOINT_SPACE_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    PREFERRED_AXIS_FIELD_NUMBER: _ClassVar[int]
    RESIDUAL_FIELD_NUMBER: _ClassVar[int]
    AUTO_K_FIELD_NUMBER: _ClassVar[int]
    SPARSITY_FIELD_NUMBER: _ClassVar[int]
    ALTERNATE_FIELD_NUMBER: _ClassVar[int]
    ALTERNATION_WEIGHT_FIELD_NUMBER: _ClassVar[int]
    CLOCK_HZ_FIELD_NUMBER: _ClassVar[int]
    PATTERN_FIELD_NUMBER: _ClassVar[int]
    MAX_JOINT_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    START_FROM_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    kind: JobKind
    character: str
    method: DiscoveryMethod
    count: int
    budget: int
    seed: int
    steps: int
    checkpoint_every: int
    validation_episodes: int
    validation_beats: int
    validation_moves: int
    balance_guard: float
    balance_reflex: float
    energy: str
    speed: float
    coactivations: _containers.RepeatedScalarFieldContainer[int]
    top_k: int
    random_k: int
    selection_seed: int
    joint_space: bool
    seconds: float
    preferred_axis: str
    residual: float
    auto_k: int
    sparsity: float
    alternate: _containers.RepeatedScalarFieldContainer[str]
    alternation_weight: float
    clock_hz: float
    pattern: _containers.RepeatedCompositeFieldContainer[PatternTerm]
    max_joint_velocity: float
    start_from: str
    velocity_tolerance: float
    def __init__(self, kind: _Optional[_Union[JobKind, str]] = ..., character: _Optional[str] = ..., method: _Optional[_Union[DiscoveryMethod, str]] = ..., count: _Optional[int] = ..., budget: _Optional[int] = ..., seed: _Optional[int] = ..., steps: _Optional[int] = ..., checkpoint_every: _Optional[int] = ..., validation_episodes: _Optional[int] = ..., validation_beats: _Optional[int] = ..., validation_moves: _Optional[int] = ..., balance_guard: _Optional[float] = ..., balance_reflex: _Optional[float] = ..., energy: _Optional[str] = ..., speed: _Optional[float] = ..., coactivations: _Optional[_Iterable[int]] = ..., top_k: _Optional[int] = ..., random_k: _Optional[int] = ..., selection_seed: _Optional[int] = ..., joint_space: _Optional[bool] = ..., seconds: _Optional[float] = ..., preferred_axis: _Optional[str] = ..., residual: _Optional[float] = ..., auto_k: _Optional[int] = ..., sparsity: _Optional[float] = ..., alternate: _Optional[_Iterable[str]] = ..., alternation_weight: _Optional[float] = ..., clock_hz: _Optional[float] = ..., pattern: _Optional[_Iterable[_Union[PatternTerm, _Mapping]]] = ..., max_joint_velocity: _Optional[float] = ..., start_from: _Optional[str] = ..., velocity_tolerance: _Optional[float] = ...) -> None: ...

class PatternTerm(_message.Message):
    __slots__ = ("coactivation", "amplitude", "phase")
    COACTIVATION_FIELD_NUMBER: _ClassVar[int]
    AMPLITUDE_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    coactivation: int
    amplitude: float
    phase: float
    def __init__(self, coactivation: _Optional[int] = ..., amplitude: _Optional[float] = ..., phase: _Optional[float] = ...) -> None: ...

class GetJobRequest(_message.Message):
    __slots__ = ("job_id",)
    JOB_ID_FIELD_NUMBER: _ClassVar[int]
    job_id: str
    def __init__(self, job_id: _Optional[str] = ...) -> None: ...

class ListJobsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListJobsResponse(_message.Message):
    __slots__ = ("jobs",)
    JOBS_FIELD_NUMBER: _ClassVar[int]
    jobs: _containers.RepeatedCompositeFieldContainer[Job]
    def __init__(self, jobs: _Optional[_Iterable[_Union[Job, _Mapping]]] = ...) -> None: ...

class JobResult(_message.Message):
    __slots__ = ("artifact", "moves", "validations", "steps", "exported_steps", "validation_bas", "resumed_from", "json")
    ARTIFACT_FIELD_NUMBER: _ClassVar[int]
    MOVES_FIELD_NUMBER: _ClassVar[int]
    VALIDATIONS_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    EXPORTED_STEPS_FIELD_NUMBER: _ClassVar[int]
    VALIDATION_BAS_FIELD_NUMBER: _ClassVar[int]
    RESUMED_FROM_FIELD_NUMBER: _ClassVar[int]
    JSON_FIELD_NUMBER: _ClassVar[int]
    artifact: str
    moves: int
    validations: int
    steps: int
    exported_steps: int
    validation_bas: float
    resumed_from: int
    json: str
    def __init__(self, artifact: _Optional[str] = ..., moves: _Optional[int] = ..., validations: _Optional[int] = ..., steps: _Optional[int] = ..., exported_steps: _Optional[int] = ..., validation_bas: _Optional[float] = ..., resumed_from: _Optional[int] = ..., json: _Optional[str] = ...) -> None: ...

class Job(_message.Message):
    __slots__ = ("id", "kind", "character", "state", "stage", "done", "total", "message", "created", "updated", "request", "result")
    ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    CHARACTER_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    STAGE_FIELD_NUMBER: _ClassVar[int]
    DONE_FIELD_NUMBER: _ClassVar[int]
    TOTAL_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    CREATED_FIELD_NUMBER: _ClassVar[int]
    UPDATED_FIELD_NUMBER: _ClassVar[int]
    REQUEST_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    id: str
    kind: JobKind
    character: str
    state: JobState
    stage: str
    done: float
    total: float
    message: str
    created: float
    updated: float
    request: StartJobRequest
    result: JobResult
    def __init__(self, id: _Optional[str] = ..., kind: _Optional[_Union[JobKind, str]] = ..., character: _Optional[str] = ..., state: _Optional[_Union[JobState, str]] = ..., stage: _Optional[str] = ..., done: _Optional[float] = ..., total: _Optional[float] = ..., message: _Optional[str] = ..., created: _Optional[float] = ..., updated: _Optional[float] = ..., request: _Optional[_Union[StartJobRequest, _Mapping]] = ..., result: _Optional[_Union[JobResult, _Mapping]] = ...) -> None: ...
