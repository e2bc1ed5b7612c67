"""Paper-style tables and figures of a benchmark RUN (`i2pbench report`).

`run_data.load_run` reads the RUN, `tables` builds the Table 1 / Table 2 / pose-error / runtime layouts,
`latex` and `markdown` render them (CSV through `Table.to_frame`), `figures` draws the PNGs, and
`build.write_report` writes everything under one folder.
"""
