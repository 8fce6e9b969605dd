"""scanseg's root: the base of the one exception tree (:mod:`scanseg.errors`).

The product lives in the packages beside this one: :mod:`driver` (CoLa codec, transports, the
LMS100 session), :mod:`segmenter` (line extraction, numpy only), :mod:`fakesensor` (the LMS100
emulator), :mod:`service` (the daemon and the ``scanseg`` command) and :mod:`harness`
(benchmarks, evaluation, soak, fault matrix, fuzzing).
"""
