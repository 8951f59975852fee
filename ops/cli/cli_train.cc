// matscan train: the training set in the database.

#include <cstdio>

#include "ops/cli/cli.h"
#include "ops/cli/reflectance_flags.h"
#include "ops/cli/storage_call.h"
#include "proto/message_io.h"
#include "storage/database.h"
#include "worker/training/training_set.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan train <list|add|remove|import|export> [flags] [--db D]\n\n"
    "The training set: materials (name, family, provenance) and their samples\n"
    "(canonical signatures). Classification compares a region with every sample.\n\n"
    "  matscan train list [--json]\n"
    "  matscan train add --name N [--family F] [--source S]\n"
    "                    (--signature F | --observations F [fit flags]) [--model M]\n"
    "      adds a sample (a signature file, or a swatch's observations fitted first,\n"
    "      kept with a summary of the directions they saw); creates the material\n"
    "      when it is new\n"
    "  matscan train remove --name N\n"
    "  matscan train import (--file F | --default) [--mode fail|replace|add]\n"
    "      imports a matscan.TrainingSet (.txtpb, .json or .pb) in one transaction;\n"
    "      --default is the built-in set of the thesis's 13 materials; --mode says\n"
    "      what to do with a material that exists: fail (default: nothing is\n"
    "      imported), replace it, or add the samples to it\n"
    "  matscan train export --out F | --default --out F\n"
    "      writes the database's (or the built-in) training set\n\n"
    "  --db D   the database [$MATSCAN_DB or ./matscan.db]\n\n"
    "examples:\n"
    "  matscan train import --default --db scans.db\n"
    "  matscan train add --name \"oak veneer\" --family tile --observations swatch.pb\n"
    "  matscan train export --out training.json\n";

TrainingSet Canonical(const TrainingSet& set, const std::string& what) {
  try {
    return CanonicalTrainingSet(set);
  } catch (const std::invalid_argument& e) {
    throw Failure(what + ": " + e.what());
  }
}

int List(Args& args) {
  const std::string db_path = DatabasePath(args);
  const bool json = args.Flag("--json");
  args.Finish();
  const auto db = storage::OpenDatabase(db_path);
  if (json) {
    std::printf("%s\n", ToJson(db->LoadTrainingSet()).c_str());
    return 0;
  }
  const std::vector<storage::MaterialInfo> materials = db->ListMaterials();
  if (materials.empty()) {
    std::printf("the training set in %s is empty (try: matscan train import --default)\n",
                db_path.c_str());
    return 0;
  }
  std::printf("%-16s %-8s %7s  %s\n", "material", "family", "samples", "source");
  for (const storage::MaterialInfo& m : materials) {
    std::printf("%-16s %-8s %7lld  %s\n", m.name.c_str(), m.family.c_str(),
                static_cast<long long>(m.num_samples), m.source.c_str());
  }
  return 0;
}

}  // namespace

long long AddTrainingSample(storage::Database& db, const std::string& db_path, const std::string& name,
                            const std::string& family, const std::string& source, const TrainingSample& sample) {
  TrainingSet one;
  Material* m = one.add_materials();
  m->set_name(name);
  m->set_family(family);
  m->set_source(source);
  *m->add_samples() = sample;
  one = Canonical(one, "sample");
  return StorageCall([&] {
    db.ImportTrainingSet(one, storage::ImportMode::kAddSamples);
    const auto info = db.FindMaterial(name);
    if (!info) throw Failure(db_path + ": the material '" + name + "' is not there after adding its sample");
    return static_cast<long long>(info->num_samples);
  });
}

namespace {

int Add(Args& args) {
  const std::string name = args.Require("--name");
  const std::string family = args.Value("--family", "");
  const std::string source = args.Value("--source", "");
  const SignatureSource signature_source = SignatureSourceFlags(args);
  const auto& [signature_path, observations_path, model, fit_options] = signature_source;
  const std::string db_path = DatabasePath(args);
  args.Finish();

  TrainingSample sample;
  sample.set_model(model);
  if (signature_path) {
    sample.set_source(source.empty() ? *signature_path : source);
    *sample.mutable_signature() = ReadSignature(*signature_path);
  } else {
    const RegionObservations observations = ReadObservations(*observations_path);
    const FitResult fit = FitOrFail(observations, fit_options, *observations_path);
    sample.set_source(source.empty() ? *observations_path : source);
    *sample.mutable_signature() = fit.signature;
    sample.set_observations(fit.report.observations_used());
    sample.set_rmse(fit.report.rmse());
    // What the swatch saw, so that classification can compare where it was seen.
    *sample.mutable_observed() = SummariseObservations(observations, fit.signature, model, ObservationMatchOptions{});
  }
  const auto db = storage::OpenDatabase(db_path);
  const long long samples = AddTrainingSample(*db, db_path, name, family, source, sample);
  std::printf("added a sample to '%s' (%lld samples)\n", name.c_str(), samples);
  return 0;
}

int Remove(Args& args) {
  const std::string name = args.Require("--name");
  const std::string db_path = DatabasePath(args);
  args.Finish();
  const auto db = storage::OpenDatabase(db_path);
  if (!db->RemoveMaterial(name)) throw Failure("no material named '" + name + "' in " + db_path);
  std::printf("removed '%s'\n", name.c_str());
  return 0;
}

int Import(Args& args) {
  const std::optional<std::string> file = args.Value("--file");
  const bool builtin = args.Flag("--default");
  if (file.has_value() == builtin) throw UsageError("give exactly one of --file and --default");
  const std::string mode_name = args.Value("--mode", "fail");
  storage::ImportMode mode;
  if (mode_name == "fail") {
    mode = storage::ImportMode::kFailOnConflict;
  } else if (mode_name == "replace") {
    mode = storage::ImportMode::kReplace;
  } else if (mode_name == "add") {
    mode = storage::ImportMode::kAddSamples;
  } else {
    throw UsageError("--mode must be fail, replace or add, not '" + mode_name + "'");
  }
  const std::string db_path = DatabasePath(args);
  args.Finish();
  TrainingSet set;
  if (builtin) {
    set = DefaultTrainingSet();
  } else {
    try {
      ReadMessage(*file, &set);
    } catch (const MessageIoError& e) {
      throw Failure(e.what());
    }
    set = Canonical(set, *file);
  }
  const auto db = storage::OpenDatabase(db_path);
  db->ImportTrainingSet(set, mode);
  std::printf("imported %d materials into %s\n", set.materials_size(), db_path.c_str());
  return 0;
}

int Export(Args& args) {
  const std::string out = args.Require("--out");
  const bool builtin = args.Flag("--default");
  const std::string db_path = DatabasePath(args);
  args.Finish();
  if (builtin) {
    if (FormatForPath(out) == MessageFormat::kText) {
      WriteStringToFileAtomic(out, DefaultTrainingSetText());
    } else {
      WriteMessage(out, DefaultTrainingSet());
    }
  } else {
    WriteMessage(out, storage::OpenDatabase(db_path)->LoadTrainingSet());
  }
  std::printf("wrote %s\n", out.c_str());
  return 0;
}

}  // namespace

int RunTrain(const std::vector<std::string>& argv) {
  if (argv.empty() || argv[0] == "--help" || argv[0] == "-h" || argv[0] == "help") {
    std::fputs(kHelp, argv.empty() ? stderr : stdout);
    return argv.empty() ? 2 : 0;
  }
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  const std::string verb = argv[0];
  Args args(std::vector<std::string>(argv.begin() + 1, argv.end()));
  if (verb == "list") return List(args);
  if (verb == "add") return Add(args);
  if (verb == "remove") return Remove(args);
  if (verb == "import") return Import(args);
  if (verb == "export") return Export(args);
  throw UsageError("unknown train command '" + verb + "' (list, add, remove, import, export)");
}

}  // namespace matscan::cli
