import pytest

from doremi_bt.episode import Episode


def run_ticks(episode: Episode, count: int) -> None:
    """Tick and step the world ``count`` times (stopping early if the episode ends)."""
    for _ in range(count):
        if episode.tick():
            return
        episode.step_world()


@pytest.fixture
def ticks():
    return run_ticks
