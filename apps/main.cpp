// carpus: the command-line tool. Builds the CLI11 application from the registered subcommands
// (commands.h), runs the chosen one and turns every failure into one line on stderr:
//   carpus: error: <message>
// with exit code 2 for a wrong command line, 1 for bad input or an unwritable output, 3 for an
// internal error.
#include <algorithm>
#include <exception>
#include <iostream>
#include <new>
#include <string>
#include <utility>

#include "carpus/surface/allocator.h"
#include "carpus/surface/error.h"
#include "commands.h"

namespace {

constexpr int kExitInput = 1;
constexpr int kExitUsage = 2;
constexpr int kExitInternal = 3;

// One line: newlines and tabs of multi-line messages become spaces.
std::string oneLine(std::string message) {
  for (char& c : message)
    if (c == '\n' || c == '\r' || c == '\t') c = ' ';
  while (!message.empty() && message.back() == ' ') message.pop_back();
  return message;
}

int fail(int code, const std::string& message) {
  std::cout.flush();
  std::cerr << "carpus: error: " << oneLine(message) << std::endl;
  return code;
}

std::string commandList(const std::vector<carpus::cli::Command>& commands) {
  std::string list;
  for (const auto& c : commands) list += (list.empty() ? "" : ", ") + c.name;
  return list;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace carpus::cli;
  carpus::retainFreedMemory();  // fits allocate a new system per iteration (allocator.h)
  std::vector<Command> commands = commandRegistry();
  std::stable_sort(commands.begin(), commands.end(),
                   [](const Command& a, const Command& b) { return a.order < b.order; });

  CLI::App app{"carpus: smooth manifold surfaces of wrist bones, their fit, kinematics and joint-space "
               "analysis.",
               "carpus"};
  app.require_subcommand(1);
#ifdef CARPUS_VERSION
  app.set_version_flag("--version", std::string("carpus ") + CARPUS_VERSION);
#endif
  app.footer("Run 'carpus <command> --help' for the options of a command. Exit codes: 0 success, "
             "1 bad input or unwritable output, 2 wrong command line, 3 internal error.");
  std::vector<std::pair<CLI::App*, CommandRunner>> runners;
  try {
    for (Command& c : commands) {
      CLI::App* sub = app.add_subcommand(c.name, c.summary);
      runners.emplace_back(sub, c.setup(*sub));
    }
  } catch (const std::exception& e) {
    return fail(kExitInternal, std::string("internal error: ") + e.what());
  }

  // Friendlier messages than CLI11's for the two most common slips.
  if (argc < 2)
    return fail(kExitUsage, "a command is required (" + commandList(commands) + "); see 'carpus --help'");
  const std::string first = argv[1];
  if (!first.empty() && first[0] != '-' &&
      std::none_of(commands.begin(), commands.end(), [&](const Command& c) { return c.name == first; }))
    return fail(kExitUsage, "unknown command '" + first + "' (commands: " + commandList(commands) +
                                "); see 'carpus --help'");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help
    return fail(kExitUsage, e.what());
  }

  try {
    for (auto& [sub, run] : runners)
      if (sub->parsed()) return run();
    return fail(kExitUsage, "a command is required; see 'carpus --help'");
  } catch (const UsageError& e) {
    return fail(kExitUsage, e.what());
  } catch (const CLI::ParseError& e) {
    return fail(kExitUsage, e.what());
  } catch (const carpus::InvalidInput& e) {
    return fail(kExitInput, e.what());
  } catch (const carpus::InternalError& e) {
    return fail(kExitInternal, std::string("internal error: ") + e.what());
  } catch (const std::bad_alloc&) {
    return fail(kExitInput, "out of memory");
  } catch (const std::exception& e) {
    return fail(kExitInput, e.what());
  }
}
