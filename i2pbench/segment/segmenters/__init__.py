"""The built-in 2D segmenters, one module per family; `SEGMENTERS` (in `..base`) finds every `Segmenter`
subclass defined here (a new module with a `Segmenter` subclass and its `name` is enough)."""
