// The subcommands of the `carpus` command-line tool and what they share. Each subcommand lives in
// its own apps/cmd_<name>.cpp and registers itself with CARPUS_REGISTER_COMMAND, so adding one
// (distance, fit, phantom, register, kinematics, analyze, convert, ...) touches no other file.
//
// Failure convention (docs/cli.md): every error ends the program with one line
// "carpus: error: <message>" on stderr. UsageError (a wrong command line) exits with 2,
// carpus::InvalidInput (bad input file, unwritable output, ...) with 1, an internal error with 3.
// A command computes everything first and writes its outputs last, through the library's atomic
// writers, so a failure leaves no half-written file behind.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace carpus::cli {

/// A command line that is wrong in itself (option value out of range, unsupported output format):
/// exit code 2, like a CLI11 parse error.
class UsageError : public std::runtime_error {
 public:
  explicit UsageError(const std::string& message) : std::runtime_error(message) {}
};

/// Runs a parsed subcommand; returns the exit code (0 on success) or throws.
using CommandRunner = std::function<int()>;

/// One subcommand: `setup` declares its positionals and options on the CLI11 subcommand (binding
/// them to state it owns) and returns the runner that main() calls when that subcommand was chosen.
struct Command {
  std::string name;     ///< e.g. "surface"
  std::string summary;  ///< one line for `carpus --help`
  int order = 100;      ///< position in `carpus --help` (smaller first)
  std::function<CommandRunner(CLI::App&)> setup;
};

/// All registered commands, in registration order (main() sorts them by `order`).
std::vector<Command>& commandRegistry();

struct RegisterCommand {
  explicit RegisterCommand(Command command) { commandRegistry().push_back(std::move(command)); }
};

#define CARPUS_CLI_CONCAT2(a, b) a##b
#define CARPUS_CLI_CONCAT(a, b) CARPUS_CLI_CONCAT2(a, b)
/// CARPUS_REGISTER_COMMAND("name", "summary", order, setupFunction) at namespace scope of a .cpp file.
#define CARPUS_REGISTER_COMMAND(name, summary, order, setup)                            \
  static const ::carpus::cli::RegisterCommand CARPUS_CLI_CONCAT(carpusCommand_, __LINE__) { \
    ::carpus::cli::Command { name, summary, order, setup }                              \
  }

// --- shared helpers (cli_support.cpp)

/// CLI11 validator for a continuity order: an integer >= 1 or "inf" (also "infinity").
const CLI::Validator& continuityValidator();
/// Parses a value accepted by continuityValidator(); "inf" -> carpus::kSmoothInfinity.
int parseContinuity(const std::string& text);
/// JSON value of a continuity order: the number, or "inf".
nlohmann::json continuityJson(int k);

/// Checks, before any work is done, that `path` can be created: its folder exists, is a folder
/// and is writable. Throws carpus::InvalidInput "<path>: cannot write: ..." otherwise.
void checkOutputPath(const std::string& path);
/// Checks, before any work is done, that folder `path` exists or can be created: the nearest
/// existing ancestor is a folder. Throws carpus::InvalidInput "<path>: cannot write ..." otherwise.
void checkOutputFolder(const std::string& path);
/// Called when a run has computed everything and starts writing into folder `dir`: removes the
/// completion marker `dir/marker` (written last, so a folder without it holds an unfinished run)
/// and the temporary files a killed earlier run left (removeStaleTemporaryFiles). Finished files
/// of the earlier run stay until they are replaced atomically.
void beginOutputWrites(const std::string& dir, const std::string& marker);

/// Finds a bundled data file (relative path, e.g. "generators/genus2.obj") in $CARPUS_DATA_DIR,
/// then the source tree's data/ folder, then the installed share/carpus folder. Throws InvalidInput
/// listing the folders searched when it is in none of them.
std::string findDataFile(const std::string& relativePath);

/// Writes `value` as one line of JSON on stdout.
void printJson(const nlohmann::json& value);

}  // namespace carpus::cli
