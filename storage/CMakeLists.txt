# SQLite storage: schema, migrations and the data access layer (training set,
# job state); the content-addressed blob store; checksums of stored files.
# No protocol code.
add_library(matscan_storage database.cc sqlite_db.cc job_store.cc results.cc dashboard.cc blob_store.cc checksum.cc query.cc)
target_include_directories(matscan_storage PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_storage PUBLIC matscan_proto PRIVATE SQLite::SQLite3 OpenSSL::Crypto)
