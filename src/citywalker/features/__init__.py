"""Stage 2b: the feature cache of a frozen image encoder over a dataset (`citywalker features`).

`cache_features(dataset, "efficientnet-lite0")` encodes every pose row once (`citywalker.features.job`); the files
it writes are described in `citywalker.dataset.feature_cache`.
"""

from citywalker.features.job import CacheSummary, cache_features, encode_clip

__all__ = ["CacheSummary", "cache_features", "encode_clip"]
