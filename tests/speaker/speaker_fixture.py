"""What the speaker tests' small real R2R set is made of (`conftest.small_r2r` builds it);
a module of its own so the tests import it by a name no other `conftest` shares."""

SCANS = ("17DRP5sb8fy", "1LXtFkjw3qL", "1pXnuDYAj8r")
"""Three R2R training scans (the first three by name)."""

ANGLE_REPEAT = 2
"""Angle features `4 * ANGLE_REPEAT` per view: small, the sizes do not matter here."""
