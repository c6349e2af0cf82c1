"""``sim_bench.kernels``: the jobs that fill numba's cache, and what tells they are done."""

from sim_bench import kernels


def test_a_process_that_warmed_up_the_model_has_its_kernels_loaded():
    assert kernels.loaded()


def test_every_job_names_the_kernels_it_compiles():
    for stage in kernels.STAGES:
        for job in stage:
            assert kernels._kernels_of(job) and isinstance(kernels.cached(job), bool)


def test_unknown_jobs_are_refused_with_the_list(capsys):
    assert kernels.main(["no_such_job"]) == 2
    err = capsys.readouterr().err
    assert "no_such_job" in err and all(job.__name__ in err for stage in kernels.STAGES for job in stage)
