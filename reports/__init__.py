"""Paper-style tables and figures of a benchmark RUN (`i2pbench report`; docs/report.md).

`run_data.load_run` reads the RUN, `tables` builds the layouts (Tables 1 to 6, the supplement's pooled and
runtime tables) as `model.Table`s with the paper's printed rows beside the measured ones (`reference`) and
the common captions (`captions`), `latex` and `markdown` render them (CSV through `Table.to_frame`), `figures`
and `pictures` draw the PNGs, and `build.write_report` writes everything under one folder.
"""
