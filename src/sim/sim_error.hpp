// The one error type the flight simulator throws at its boundaries (bad configuration, unusable
// map, malformed route file). The message says what was wrong and what to change.
#pragma once

#include <stdexcept>
#include <string>

namespace orthonav::sim {

class SimError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace orthonav::sim
