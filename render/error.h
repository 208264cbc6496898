// Error types every front end maps to its own form (HTTP 4xx JSON, CLI exit code 2).
#pragma once
#include <stdexcept>
#include <string>

namespace clshade {

// A request that breaks the scene contract. `path` is a JSON pointer ("/lights/2/cutoff"),
// `rule` the broken rule ("must be within [0, 90]"); what() is "path: rule".
class RequestError : public std::runtime_error {
 public:
  RequestError(std::string path, std::string rule)
      : std::runtime_error((path.empty() ? std::string("/") : path) + ": " + rule),
        path_(std::move(path)), rule_(std::move(rule)) {}
  const std::string& path() const { return path_; }
  const std::string& rule() const { return rule_; }

 private:
  std::string path_;
  std::string rule_;
};

// A mesh file that cannot be imported. what() is "<format>: <where>: <problem>",
// where is "line N" for text formats and "byte N" for binary ones (or empty).
class MeshError : public std::runtime_error {
 public:
  MeshError(std::string format, std::string where, std::string problem)
      : std::runtime_error(format + ": " + (where.empty() ? "" : where + ": ") + problem),
        format_(std::move(format)), where_(std::move(where)), problem_(std::move(problem)) {}
  const std::string& format() const { return format_; }
  const std::string& where() const { return where_; }
  const std::string& problem() const { return problem_; }

 private:
  std::string format_;
  std::string where_;
  std::string problem_;
};

// A valid request whose cost is over a configured limit (HTTP 422).
class CostError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace clshade
