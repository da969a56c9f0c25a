"""Names that cannot poison the store, deletes, quotas and errors a client can cause, against a real
`coactive serve` on loopback (a 2 MB store quota, songs up to 15 s). Tests run in order."""

import json
import subprocess
import sys

import grpc
import pytest

from client_plugin.batch import Client, upload_requests
from service.api import coactive_pb2 as pb

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    return tmp_path_factory.mktemp("rules-home")


@pytest.fixture(scope="module")
def server(home, small_server_args, local_server):
    s = local_server(home, *small_server_args, "--max-store-mb", "2", "--max-song-minutes", "0.25")
    yield s
    s.stop()


@pytest.fixture(scope="module")
def client(server):
    c = Client(server.channel(), retries=0)
    yield c
    c.channel.close()


@pytest.fixture(scope="module")
def salamander_json(repo_root):
    return json.loads((repo_root / "characters" / "salamander.json").read_text())


def upload_json(client, data, filename="mine.json"):
    request = pb.UploadCharacterRequest(filename=filename, data=json.dumps(data).encode())
    return client.characters.UploadCharacter(request, timeout=60)


def upload_song(client, path, filename=None):
    requests = list(upload_requests(path))
    if filename is not None:
        requests[0].header.filename = filename
    return client.songs.UploadSong(iter(requests), timeout=60)


@pytest.fixture(scope="module")
def song(client, write_song, tmp_path_factory):
    return upload_song(client, write_song(tmp_path_factory.mktemp("song") / "module.wav", seed=100))


def leftovers(home):
    tmp = home / "service" / "artifacts" / "tmp"
    return sorted(p.name for p in tmp.iterdir()) if tmp.exists() else []


def test_a_character_name_too_long_is_refused_and_the_list_stays_readable(client, home, salamander_json, code_of):
    code, message = code_of(upload_json, client, {**salamander_json, "name": "n" * 5000})
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "longer than 64 characters" in message and len(message) < 500
    listed = client.characters.ListCharacters(pb.ListCharactersRequest(), timeout=30)
    assert [c.name for c in listed.characters if not c.builtin] == []  # nothing stored
    assert leftovers(home) == []


@pytest.mark.parametrize("name", ["tab\there", "new\nline", " padded", "dots.", "a/b", "ä" * 65, "x" * 64 + "y"])
def test_every_character_name_follows_the_one_rule(client, salamander_json, name, code_of):
    code, message = code_of(upload_json, client, {**salamander_json, "name": name})
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "name" in message and len(message) < 1000


def test_a_name_cannot_take_another_characters_id(client, salamander_json, code_of):
    lizard = upload_json(client, {**salamander_json, "name": "lizard"})
    code, message = code_of(upload_json, client, {**salamander_json, "name": lizard.id, "description": "impostor"},
                            "impostor.json")
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "looks like an id" in message
    for ref in (lizard.id, "lizard"):
        assert client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name=ref), timeout=30).id == lizard.id
    assert upload_json(client, {**salamander_json, "name": "gecko-2"}, "gecko.json").name == "gecko-2"


@pytest.mark.parametrize("filename", ["nul\0byte.wav", "x" * 300 + ".wav", "new\nline.wav", "../up.wav", ".wav"])
def test_song_file_names_are_checked_at_upload_and_leave_no_work_folder(client, home, write_song, tmp_path,
                                                                         filename, code_of):
    song = write_song(tmp_path / "ok.wav")
    code, message = code_of(upload_song, client, song, filename)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "filename" in message
    assert leftovers(home) == []


def test_uploaded_characters_are_deleted_by_name_or_id_and_built_ins_are_not(client, salamander_json, code_of):
    gecko = client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name="gecko-2"), timeout=30)
    deleted = client.characters.DeleteCharacter(pb.DeleteCharacterRequest(name=gecko.id), timeout=30)
    assert deleted.id == gecko.id and deleted.freed_bytes > 0
    for ref in (gecko.id, "gecko-2"):
        code, _ = code_of(client.characters.DescribeCharacter, pb.DescribeCharacterRequest(name=ref), timeout=30)
        assert code == grpc.StatusCode.NOT_FOUND
        code, _ = code_of(client.characters.DeleteCharacter, pb.DeleteCharacterRequest(name=ref), timeout=30)
        assert code == grpc.StatusCode.NOT_FOUND
    code, message = code_of(client.characters.DeleteCharacter, pb.DeleteCharacterRequest(name="salamander"),
                            timeout=30)
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "built-in" in message
    assert upload_json(client, {**salamander_json, "name": "gecko-2"}, "gecko.json").id != gecko.id


def test_client_errors_are_named_with_no_server_path(client, home, song, tmp_path, code_of):
    code, message = code_of(client.choreographies.Recommend,
                            pb.RecommendRequest(song_id=song.id, character="salamander", seed=-1), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "seed must be 0 or more" in message
    code, message = code_of(client.jobs.StartJob, pb.StartJobRequest(kind=pb.JOB_KIND_DISCOVERY,
                                                                     character="salamander", seed=-1), timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "seed must be 0 or more" in message
    deep = b'{"name": "deep", "links": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    code, message = code_of(client.characters.UploadCharacter,
                            pb.UploadCharacterRequest(filename="deep.json", data=deep), timeout=60)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "nested too deep" in message
    raw = client.channel.unary_unary("/coactive.v1.Characters/DescribeCharacter")
    code, message = code_of(raw, b"\xff\xff\xff\xff", timeout=30)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "does not parse" in message
    code, message = code_of(client.characters.DescribeCharacter, pb.DescribeCharacterRequest(name="x" * 16_000),
                            timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND and len(message) < 1000
    noise = tmp_path / "noise.wav"
    noise.write_bytes(b"RIFF" + b"\1" * 5000)
    code, message = code_of(upload_song, client, noise)
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "not audio" in message
    assert str(home) not in message and "/tmp" not in message and "artifacts" not in message


def test_a_song_longer_than_the_limit_is_refused(client, home, tmp_path, code_of):
    import soundfile as sf

    from service.music.songgen import SongSpec, synthesize

    s = synthesize(SongSpec(bpm=120, duration=20), seed=0)
    path = tmp_path / "long.wav"
    sf.write(path, s.y, s.sr)
    code, message = code_of(upload_song, client, path)
    assert code == grpc.StatusCode.RESOURCE_EXHAUSTED and "up to 0.25 minutes" in message
    assert leftovers(home) == [] and len(list((home / "service" / "artifacts").glob("songs/*"))) == 1  # the module's


def test_the_store_quota_refuses_uploads_and_a_delete_makes_room(client, home, write_song, tmp_path, code_of):
    stored, refused = [], None
    for seed in range(10):  # 12 s songs of about 530 KB into a 2 MB store
        path = write_song(tmp_path / f"s{seed}.wav", seed=seed)
        try:
            stored.append(upload_song(client, path))
        except grpc.RpcError as e:
            refused = (path, e.code(), e.details())
            break
    assert refused and refused[1] == grpc.StatusCode.RESOURCE_EXHAUSTED and "DeleteSong" in refused[2]
    kept = sorted(p.stem for p in (home / "service" / "artifacts" / "songs").iterdir())
    assert len(kept) == len(stored) + 1  # the module's song and these; nothing of the refused upload
    deleted = client.songs.DeleteSong(pb.DeleteSongRequest(song_id=stored[0].id), timeout=30)
    assert deleted.freed_bytes == stored[0].size
    code, _ = code_of(client.songs.AnalyzeSong, pb.AnalyzeSongRequest(song_id=stored[0].id), timeout=30)
    assert code == grpc.StatusCode.NOT_FOUND
    assert upload_song(client, refused[0]).id
    assert leftovers(home) == []


def test_serve_refuses_a_public_bind_without_tls_and_reads_the_token_from_a_file(tmp_path):
    token = tmp_path / "token"
    token.write_text("s3cret\n")
    serve = [sys.executable, "-m", "service.cli", "serve", "--port", "0"]
    out = subprocess.run(serve + ["--host", "0.0.0.0", "--token-file", str(token)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 3 and "without TLS" in out.stderr and "--insecure" in out.stderr
    assert "s3cret" not in out.stderr
    out = subprocess.run(serve + ["--token-file", str(tmp_path / "missing")], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 3 and "cannot read --token-file" in out.stderr


def test_kill_9_keeps_every_acknowledged_delete_and_nothing_refused(server, client, home, salamander_json,
                                                                    write_song, tmp_path, code_of):
    lizard = client.characters.DescribeCharacter(pb.DescribeCharacterRequest(name="lizard"), timeout=30)
    client.characters.DeleteCharacter(pb.DeleteCharacterRequest(name="lizard"), timeout=30)
    code, _ = code_of(upload_song, client, write_song(tmp_path / "one-too-many.wav", seed=42))
    assert code == grpc.StatusCode.RESOURCE_EXHAUSTED  # the store is full since the quota test
    songs = sorted(p.name for p in (home / "service" / "artifacts" / "songs").iterdir())
    assert leftovers(home) == []
    server.kill()
    server.start()
    with server.channel() as channel:
        again = Client(channel, retries=0)
        code, _ = code_of(again.characters.DescribeCharacter, pb.DescribeCharacterRequest(name=lizard.id),
                          timeout=30)
        assert code == grpc.StatusCode.NOT_FOUND
        names = [c.name for c in again.characters.ListCharacters(pb.ListCharactersRequest(), timeout=30).characters]
        assert "lizard" not in names and "gecko-2" in names
    assert not (home / "service" / "artifacts" / "characters" / lizard.id).exists()
    assert sorted(p.name for p in (home / "service" / "artifacts" / "songs").iterdir()) == songs
