// One exception type for every user-facing error: the message says what and where, in one line.
#pragma once

#include <stdexcept>
#include <string>

namespace lidarnn {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace lidarnn
