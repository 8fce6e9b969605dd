"""The harness: benchmarks, the evaluation suite, soak, fault matrix and fuzzing.

It sits on top of every product package (driver, segmenter, fakesensor, service) and none of them
imports it; only the ``scanseg bench`` and ``scanseg eval`` commands (:mod:`service.cli.bench`,
:mod:`service.cli.eval`) call into it.

Modules: :mod:`harness.bench` (``decode``, ``segment``, ``driver``, ``pipeline``: the ``scanseg
bench`` kinds), :mod:`harness.eval_suite` (``scanseg eval``; its scenes :mod:`harness.scenes`,
its matching rule and scores :mod:`harness.evaluation`), :mod:`harness.soak` (``bench soak`` and
the fault matrix table), :mod:`harness.faultmatrix` (one fake-sensor fault against ``serve``),
:mod:`harness.fuzz` (``bench fuzz``: the CoLa codec and capture readers under random input).
"""
