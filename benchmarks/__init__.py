"""madr's benchmark harness: one script per question, each regenerating its own table from its own records.

Every ``benchmarks/X.py`` answers one question (``benchmarks/README.md`` lists them with the command and the
current numbers) and runs as a file from the repository root::

    .venv/bin/python benchmarks/frontier.py --budgets quick --variants vanilla-band-lfeat --seeds 0

or, the same, as a module: ``.venv/bin/python -m benchmarks.frontier ...``. What several scripts share lives in
``benchmarks.harness``: running ``madr`` (``sh``, ``MADR``, ``REPO``), the JSON results files (``store``,
``load_results``, ``save_results``), the statistics over seeds (``mean_std``, ``se_mean``, ``difference``,
``fmt``, ``percent``) and the training variants, which are data (``benchmarks/variants/<system>.yaml``, read by
``load_variants``), not code. Records go to ``benchmarks/<script>/results.json`` or ``benchmarks/results/``,
runs to ``runs/`` (not committed).

A script run as a file has ``benchmarks/`` on ``sys.path``, not the repository root, so before importing the
package it calls ``benchmarks/_bootstrap.py`` (the one place that touches ``sys.path``)::

    if not __package__:  # run as a file: make the `benchmarks` package importable
        import _bootstrap
        _bootstrap.repo_on_path()
    from benchmarks.harness import sh  # noqa: E402
"""
