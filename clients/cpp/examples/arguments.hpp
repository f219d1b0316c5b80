// The command-line walk the examples share: options by name, the rest in order.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace examples {

// Walks argv[1..]. An argument starting with "--" is an option: it goes to
// option(name, value), where value() takes the next argument as the option's value
// (std::invalid_argument "NAME needs a value" when there is none), and which returns
// false for a name it does not know (std::invalid_argument "unknown option NAME").
// Returns the other arguments, in order.
template <class Option>
std::vector<std::string> parse_arguments(int argc, char** argv, Option option) {
    std::vector<std::string> positional;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto value = [&]() -> std::string {
            if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
            return argv[++i];
        };
        if (a.rfind("--", 0) != 0) positional.push_back(a);
        else if (!option(a, value)) throw std::invalid_argument("unknown option " + a);
    }
    return positional;
}

}  // namespace examples
