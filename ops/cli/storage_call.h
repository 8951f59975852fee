#pragma once
// The storage layer's errors are already one line naming what was wrong (the
// file, the batch, the statement): a command reading the database passes them
// on as its Failure (exit 1).

#include "ops/cli/args.h"
#include "storage/database.h"

namespace matscan::cli {

// f(), with a StorageError thrown as Failure.
template <typename F>
auto StorageCall(F&& f) {
  try {
    return f();
  } catch (const storage::StorageError& e) {
    throw Failure(e.what());
  }
}

}  // namespace matscan::cli
