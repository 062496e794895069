"""Features: per-frame segment masks and their embeddings (the stage after the source).

:mod:`.segmenters` and :mod:`.embedders` are the two pluggable roles; :mod:`.segments`
runs both over a frame set with the cache; :mod:`.masks` and :mod:`.common` hold the
helpers they share.
"""
