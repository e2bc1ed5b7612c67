"""Paper-style tables and figures of a benchmark RUN (`i2pbench report`; docs/report.md).

`run_data.load_run` reads the RUN, `tables` builds the layouts (Tables 1 to 6, the supplement's pooled and
runtime tables; `ablations` and `runtime` the paper's ablation and timing layouts on its pieces, `contents`
lists them all) as `model.Table`s with the paper's printed rows beside the measured ones (`reference`), the
run's shared settings and the marks (`captions`); `latex`, `markdown` and `html` render them (CSV through
`Table.to_frame`), `figures` and `pictures` draw the PNGs, and `build.write_report` writes everything under
one folder.
"""
