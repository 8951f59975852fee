# The worker's blob cache without ZeroMQ (the fetch function injected).
matscan_add_test(matscan_blob_cache_test SOURCES blob_cache_test.cc LIBS matscan_blob_cache matscan_storage)
