"""Where the tests find the repository, its test data and the shared reference files,
wherever in the test tree (which mirrors the package's layers) a test file lies."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TEST_DATA = REPO / "test" / "data"
SHARED = REPO.parent / "shared"  # the authors' networks and data, beside the checkout
