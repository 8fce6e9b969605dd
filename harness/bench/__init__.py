"""The ``scanseg bench`` kinds: ``decode`` (CoLa codec), ``segment`` (the segmenter),
``driver`` (driver against the fake sensor), ``pipeline`` (fake sensor -> serve -> subscriber)."""
