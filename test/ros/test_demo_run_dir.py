"""The demo records every run into a new directory (the recorder never overwrites a bag)."""

from rcm_control.demo.runner import fresh_run_dir


def test_each_run_gets_a_new_bag_directory(tmp_path):
    first = fresh_run_dir(tmp_path / "bags")
    (first / "rr").mkdir()  # a recorded bag of the first run
    second = fresh_run_dir(tmp_path / "bags")  # same second: a suffix, never the same directory
    assert first != second and first.is_dir() and second.is_dir()
    assert (first / "rr").is_dir() and not any(second.iterdir())
