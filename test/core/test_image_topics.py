"""Which bag topic holds an eye's images: the configured name, compressed, or the rig's other name."""

from types import SimpleNamespace

from rcm_control.bag.images import image_topic_candidates
from rcm_control.bag.offline import OfflineSettings, resolve_image_topics

RECT, RAW = "/endoscope/left/image_rect_color", "/endoscope/left/image_raw"


def test_candidates_prefer_the_name_then_compressed_then_the_other_name():
    assert image_topic_candidates(RECT) == [RECT, RECT + "/compressed", RAW, RAW + "/compressed"]
    assert image_topic_candidates(RAW + "/") == [
        RAW,
        RAW + "/compressed",
        RECT,
        RECT + "/compressed",
    ]
    other = "/cam/left/image_mono"  # a name of its own: only itself and its compressed copy
    assert image_topic_candidates(other) == [other, other + "/compressed"]


def settings(left, right):
    fields = {f: None for f in OfflineSettings.__dataclass_fields__}
    return OfflineSettings(**{**fields, "left_image_topic": left, "right_image_topic": right})


def test_offline_replay_finds_an_older_recording_of_the_other_name():
    right_rect = RECT.replace("left", "right")
    bag = {RAW + "/compressed": SimpleNamespace(), right_rect: SimpleNamespace()}
    s = resolve_image_topics(settings(RECT, right_rect), bag)
    assert (s.left_image_topic, s.right_image_topic) == (RAW + "/compressed", right_rect)
    s = resolve_image_topics(settings(RECT, "/x/right/image_rect_color"), {})
    assert s.left_image_topic == RECT  # nothing found: unchanged (the caller names it missing)
