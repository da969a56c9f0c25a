"""The one name rule (service/server/names.py): what passes, what is refused, and ids kept apart."""

import pytest

from service.server.names import MAX_NAME, check_filename, check_name, is_id, shown


@pytest.mark.parametrize("name", ["a", "salamander", "song (live) 2", "Café del Mar", "AC-DC & friends!", "x" * MAX_NAME])
def test_names_that_pass(name):
    assert check_name(name, "the name", "rename it") == name


@pytest.mark.parametrize("name,why", [("", "empty"), ("x" * (MAX_NAME + 1), "longer than"),
                                      ("a\0b", "control character"), ("a\nb", "control character"),
                                      ("a\u202eb", "control character"), ("0123456789abcdef", "looks like an id"),
                                      (" lead", "may hold only"), ("trail.", "may hold only"), ("a/b", "may hold only"),
                                      ("<x>", "may hold only"), ("a@b", "may hold only")])
def test_names_that_are_refused_say_why(name, why):
    with pytest.raises(ValueError, match=why):
        check_name(name, "the name", "rename it")


def test_file_names_need_their_suffix_and_no_folders():
    assert check_filename("groove.WAV", (".wav",), "fix") == "groove.WAV"
    with pytest.raises(ValueError, match="without folders"):
        check_filename("../groove.wav", (".wav",), "fix")
    with pytest.raises(ValueError, match="must end in .wav"):
        check_filename("groove.txt", (".wav",), "fix")


def test_ids_and_names_are_apart_and_long_values_are_quoted_short():
    assert is_id("0123456789abcdef") and not is_id("0123456789ABCDEF") and not is_id("lizard")
    assert len(shown("x" * 16_000)) < 80 and "16000 characters" in shown("x" * 16_000)
