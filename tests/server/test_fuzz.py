"""Every RPC fuzzed with hypothesis against a real `coactive serve` on loopback: no request a client
can send gets INTERNAL (or UNKNOWN); whatever it gets is a status that names the client's problem.

Requests are built from the proto descriptors: each field drawn from values of its type
(short and long text, control characters, extreme numbers, NaN, random bytes, unknown enum
values) or from ids and names the server knows (an uploaded song, a choreography, a job,
salamander), so the fuzz reaches past the first lookup. Bytes that are no message at all
are sent too. Hypothesis runs derandomized: the same examples every run.
"""

import grpc
import pytest
from google.protobuf import message_factory
from google.protobuf.descriptor import FieldDescriptor
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from client_plugin.batch import Client, upload_requests
from service.api import coactive_pb2 as pb

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

METHODS = [(service.name, method) for service in pb.DESCRIPTOR.services_by_name.values() for method in service.methods]
FORBIDDEN = (grpc.StatusCode.INTERNAL, grpc.StatusCode.UNKNOWN)
FUZZ = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
KNOWN: dict[str, list] = {"strings": ["salamander", "", "0123456789abcdef"], "bytes": [b""]}
INTS = {FieldDescriptor.TYPE_INT32: 2 ** 31, FieldDescriptor.TYPE_INT64: 2 ** 63}


@pytest.fixture(scope="module")
def server(tmp_path_factory, small_server_args, local_server):
    s = local_server(tmp_path_factory.mktemp("fuzz-home"), *small_server_args, "--max-upload-mb", "1")
    yield s
    s.kill()  # a fuzzed job may be long; its worker ends with the server


@pytest.fixture(scope="module")
def known(server, write_song, tmp_path_factory, repo_root):
    """Ids the fuzz draws from: a song, a choreography of it, a job; and whole files as bytes."""
    client = Client(server.channel(), retries=0)
    path = write_song(tmp_path_factory.mktemp("fuzz-song") / "fuzz.wav")
    song = client.songs.UploadSong(upload_requests(path), timeout=60)
    client.songs.AnalyzeSong(pb.AnalyzeSongRequest(song_id=song.id), timeout=120)
    job = client.jobs.StartJob(pb.StartJobRequest(kind=pb.JOB_KIND_VOCABULARY, character="salamander"), timeout=30)
    list(client.jobs.WatchJob(pb.GetJobRequest(job_id=job.id), timeout=300))
    chor = client.choreographies.Recommend(pb.RecommendRequest(song_id=song.id, character="salamander"), timeout=60)
    KNOWN["strings"] += [song.id, chor.id, job.id, "fuzz.wav", "robot.urdf", "mine.json"]
    KNOWN["bytes"] += [path.read_bytes()[:4096], (repo_root / "characters" / "salamander.json").read_bytes()]
    client.channel.close()
    return KNOWN


def scalar(field: FieldDescriptor):
    t = field.type
    if t == FieldDescriptor.TYPE_STRING:
        return st.one_of(st.text(max_size=30), st.sampled_from(KNOWN["strings"]),
                         st.integers(60, 20_000).map(lambda n: "x" * n),
                         st.text(alphabet=st.characters(codec="utf-8", categories=["Cc", "Zs", "So"]), max_size=20))
    if t == FieldDescriptor.TYPE_BYTES:
        return st.one_of(st.binary(max_size=300), st.sampled_from(KNOWN["bytes"]))
    if t in INTS:
        bound = INTS[t]
        return st.one_of(st.integers(-bound, bound - 1), st.integers(-3, 300))
    if t == FieldDescriptor.TYPE_DOUBLE:
        return st.one_of(st.floats(), st.floats(-1, 1000))
    if t == FieldDescriptor.TYPE_BOOL:
        return st.booleans()
    if t == FieldDescriptor.TYPE_ENUM:
        return st.integers(-3, 12)  # proto3 enums are open: unknown values arrive too
    raise AssertionError(f"no strategy for field {field.full_name}")


def message(descriptor, depth: int = 0):
    """A strategy of messages of `descriptor`: any subset of its fields, each drawn by its type."""
    cls = message_factory.GetMessageClass(descriptor)
    fields = {}
    for f in descriptor.fields:
        if f.type == FieldDescriptor.TYPE_MESSAGE:
            one = message(f.message_type, depth + 1) if depth < 2 else st.none()
        else:
            one = scalar(f)
        fields[f.name] = st.lists(one, max_size=4) if f.is_repeated else one

    def build(values):
        m = cls()
        for name, value in values.items():
            f = descriptor.fields_by_name[name]
            if value is None:
                continue
            if f.is_repeated:
                target = getattr(m, name)
                if f.type == FieldDescriptor.TYPE_MESSAGE:
                    for v in value:
                        target.add().CopyFrom(v)
                else:
                    target.extend(value)
            elif f.type == FieldDescriptor.TYPE_MESSAGE:
                getattr(m, name).CopyFrom(value)
            else:
                setattr(m, name, value)
        return m

    return st.fixed_dictionaries({}, optional=fields).map(build)


def call(channel, service: str, method, request) -> grpc.StatusCode:
    """The status code of one call of `method` with `request` (a message, a list of them, or raw bytes)."""
    raw = isinstance(request, bytes)
    path = f"/{pb.DESCRIPTOR.package}.{service}/{method.name}"
    serialize = None if raw else (lambda m: m.SerializeToString())
    kind = {(False, False): channel.unary_unary, (False, True): channel.unary_stream,
            (True, False): channel.stream_unary, (True, True): channel.stream_stream}
    stub = kind[method.client_streaming, method.server_streaming](path, request_serializer=serialize)
    try:
        answer = stub(iter(request) if method.client_streaming and not raw else
                      (iter([request]) if method.client_streaming else request), timeout=5)
        if method.server_streaming:
            for _ in answer:
                pass
    except grpc.RpcError as e:
        assert e.code() not in FORBIDDEN, f"{method.name}({request!r:.300}) -> {e.code().name}: {e.details()}"
        return e.code()
    return grpc.StatusCode.OK


@pytest.mark.parametrize("service,method", METHODS, ids=[m.name for _, m in METHODS])
def test_no_request_gets_internal(server, known, service, method):
    strategy = message(method.input_type)
    if method.client_streaming:
        strategy = st.lists(strategy, min_size=0, max_size=4)

    @FUZZ
    @given(request=strategy)
    def fuzz(request):
        with server.channel() as channel:
            call(channel, service, method, request)

    fuzz()


@pytest.mark.parametrize("service,method", METHODS, ids=[m.name for _, m in METHODS])
def test_bytes_that_are_no_message_get_invalid_argument(server, service, method):
    @settings(max_examples=4, deadline=None, derandomize=True, database=None)
    @given(data=st.binary(min_size=1, max_size=64).filter(lambda b: b[0] & 7 in (3, 4, 6, 7)))
    def fuzz(data):  # a first tag byte of wire type 3, 4, 6 or 7 never parses
        with server.channel() as channel:
            assert call(channel, service, method, data) == grpc.StatusCode.INVALID_ARGUMENT

    fuzz()
