"""The durable results directory.

Its layout (`layout`), atomic writes (`atomic`), the locks and generations that keep one live
writer (`locks`), the checksummed run shards (`shards`), opening and reading a directory
(`store`) and its rows as ``uavqirl results`` prints them (`results`).
"""
