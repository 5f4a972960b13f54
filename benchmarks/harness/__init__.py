"""The pieces several benchmark scripts share: commands, results files, statistics over seeds, variants.

* ``commands``: ``sh`` (run a command in the repository root, echoed; a failure stops the script), ``MADR`` (the
  ``madr`` console script beside this interpreter), ``REPO`` (the repository root), ``subcommands`` (a script's
  ``run`` / ``table`` / ... command line), ``machine`` / ``provenance`` (CPU, JAX version and commit of a record);
* ``records``: ``store`` (replace-or-add one record of a JSON results file under a lock), ``load_results`` /
  ``save_results`` (a whole results file);
* ``stats``: ``mean_std`` (mean and sample standard deviation over seeds), ``se_mean``, ``difference`` (a
  difference of two seed means with its standard error), ``fmt`` / ``percent`` (``mean ± sd`` text);
* ``variants``: ``load_variants`` (``benchmarks/variants/<system>.yaml``: name -> method and config overrides,
  and the comparisons a table tests), ``scale_overrides`` (the ``FIELD=Nx`` override syntax).

None of them imports JAX; ``save_results`` imports ``madr.files`` when it writes.
"""
from __future__ import annotations

from .commands import MADR, REPO, machine, provenance, sh, subcommands
from .records import load_results, save_results, store
from .stats import difference, fmt, mean_std, percent, se_mean
from .variants import METHODS, VARIANTS_DIR, Comparison, Variant, VariantFile, load_variants, scale_overrides

__all__ = ["MADR", "REPO", "machine", "provenance", "sh", "subcommands", "load_results", "save_results", "store",
           "difference", "fmt", "mean_std", "percent", "se_mean", "METHODS", "VARIANTS_DIR", "Comparison", "Variant",
           "VariantFile", "load_variants", "scale_overrides"]
