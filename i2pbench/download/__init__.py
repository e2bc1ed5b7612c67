"""Fetch the open datasets from their official hosts into the raw layout `prepare` reads
(`i2pbench download`); each dataset declares its sources in its own package (`datasets/<name>/download.py`,
the converter's `download` attribute).

The modules: `spec` (what an archive and a dataset's sources are), `config` (`FetchConfig`), `fetch` (one
URL, resumable), `extract`, `integrity` (sizes and SHA-256), `runner` (`download_dataset`), `sources`
(`download_sources`: every registered dataset's declaration) and `report` (the printed tables). This
package imports none of them, so that importing a light one (`spec`, `config`) stays light.
"""
