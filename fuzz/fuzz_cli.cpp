// libFuzzer target: the carpus command line up to (not including) running a command. The input is
// split at newlines into arguments (at most 24); they are parsed by a CLI11 app with every
// registered subcommand, as main() builds it, so each option's number conversion and validator
// (Range, IsMember, the continuity validator) sees arbitrary text. Every argument also goes through
// parseContinuity(). Expected outcomes: success, CLI::ParseError, carpus::cli::UsageError.
#include <algorithm>
#include <string>
#include <vector>

#include "commands.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace carpus::cli;
  const std::string_view text = carpus::fuzz::asView(data, size);
  std::vector<std::string> args;
  std::size_t b = 0;
  while (b <= text.size() && args.size() < 24) {
    std::size_t e = text.find('\n', b);
    if (e == std::string_view::npos) e = text.size();
    args.emplace_back(text.substr(b, e - b));
    b = e + 1;
  }
  for (const std::string& a : args) {
    try {
      const int k = parseContinuity(a);
      if (k < 1) std::abort();
    } catch (const UsageError&) {
    }
  }
  CLI::App app{"carpus", "carpus"};
  app.require_subcommand(1);
  std::vector<CommandRunner> runners;  // kept, never called: no command runs
  for (Command& c : commandRegistry()) runners.push_back(c.setup(*app.add_subcommand(c.name, c.summary)));
  std::vector<std::string> reversed(args.rbegin(), args.rend());  // CLI11 takes the arguments reversed
  try {
    app.parse(reversed);
  } catch (const CLI::ParseError&) {
  } catch (const UsageError&) {
  } catch (const std::exception& e) {
    std::fprintf(stderr, "carpus fuzz: unexpected exception from the command line: %s\n", e.what());
    std::abort();
  }
  return 0;
}
