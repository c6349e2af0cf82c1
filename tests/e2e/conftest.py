import pytest


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels():
    """Campaign subprocesses compile the model and the twin world's integrator before
    their first trial; compiled here once, numba's on-disk cache serves every one of them."""
    from sim_bench.coil import CoilDrive
    from sim_bench.model import warm_up
    from sim_bench.world import SquareWaveDrive, World, WorldConfig

    warm_up()
    World(WorldConfig(), CoilDrive(), SquareWaveDrive(0.03, 0.8, 1.0), 0.0).warm_up()
