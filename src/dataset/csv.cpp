#include "dataset/csv.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "dataset/dataset.hpp"

namespace orthonav::dataset::csv {

namespace {

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r'; }

std::string_view trim(std::string_view s, size_t& leading) {
  leading = 0;
  while (leading < s.size() && is_space(s[leading])) ++leading;
  size_t end = s.size();
  while (end > leading && is_space(s[end - 1])) --end;
  return s.substr(leading, end - leading);
}

bool is_skipped(std::string_view line) {
  size_t leading = 0;
  const std::string_view t = trim(line, leading);
  return t.empty() || t.front() == '#';
}

}  // namespace

Reader::Reader(const std::filesystem::path& file) : file_(file.string()) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw DatasetError(file_, 0, 0, "cannot open file (does it exist and is it readable?)");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  content_ = buffer.str();
  // Spreadsheet exports often start with a UTF-8 byte order mark; it is not part of the first column name.
  if (content_.rfind("\xEF\xBB\xBF", 0) == 0) content_.erase(0, 3);
  if (!next_row()) throw DatasetError(file_, 0, 0, "file is empty; it needs a header row naming the columns");
  for (const Field& f : fields_) {
    if (f.text.empty()) fail(static_cast<int>(&f - fields_.data()), "empty column name in the header");
    for (const std::string& seen : header_)
      if (seen == f.text) fail(static_cast<int>(&f - fields_.data()), "column '" + seen + "' appears twice");
    header_.emplace_back(f.text);
  }
}

int Reader::column(std::string_view name) const {
  for (size_t i = 0; i < header_.size(); ++i)
    if (header_[i] == name) return static_cast<int>(i);
  return -1;
}

int Reader::required_column(std::string_view name) const {
  const int index = column(name);
  if (index >= 0) return index;
  std::string names;
  for (const std::string& h : header_) names += (names.empty() ? "" : ",") + h;
  throw DatasetError(file_, 1, 0, "missing required column '" + std::string(name) + "' (header has: " + names + ")");
}

bool Reader::next_row() {
  while (cursor_ < content_.size()) {
    const size_t end = std::min(content_.find('\n', cursor_), content_.size());
    const std::string_view line(content_.data() + cursor_, end - cursor_);
    cursor_ = end + 1;
    ++line_number_;
    if (is_skipped(line)) continue;
    split_current_line(line);
    if (!header_.empty() && fields_.size() != header_.size())
      fail(-1, "row has " + std::to_string(fields_.size()) + " fields but the header has " +
                   std::to_string(header_.size()) + " (no field may contain a comma)");
    return true;
  }
  return false;
}

void Reader::split_current_line(std::string_view line) {
  fields_.clear();
  size_t start = 0;
  while (true) {
    const size_t comma = std::min(line.find(',', start), line.size());
    size_t leading = 0;
    const std::string_view text = trim(line.substr(start, comma - start), leading);
    fields_.push_back({text, static_cast<int>(start + leading) + 1});
    if (comma == line.size()) break;
    start = comma + 1;
  }
}

bool Reader::empty(int column) const { return fields_.at(static_cast<size_t>(column)).text.empty(); }

std::string_view Reader::text(int column) const { return fields_.at(static_cast<size_t>(column)).text; }

double Reader::number(int column) const {
  const std::string_view t = text(column);
  const std::string& name = header_.at(static_cast<size_t>(column));
  if (t.empty()) fail(column, name + " is empty; a number is required");
  double value = 0.0;
  const auto [end, error] = std::from_chars(t.data(), t.data() + t.size(), value);
  if (error != std::errc() || end != t.data() + t.size())
    fail(column, name + " '" + std::string(t) + "' is not a number");
  // NaN/inf would silently poison every later computation; a recorder should leave the field empty.
  if (!std::isfinite(value)) fail(column, name + " '" + std::string(t) + "' is not a finite number");
  return value;
}

std::optional<double> Reader::optional_number(int column) const {
  if (column < 0 || empty(column)) return std::nullopt;
  return number(column);
}

void Reader::fail(int column, const std::string& problem) const {
  const int char_column = column < 0 ? 0 : fields_.at(static_cast<size_t>(column)).char_column;
  throw DatasetError(file_, line_number_, char_column, problem);
}

const std::string& checked_text(const std::filesystem::path& file, std::string_view what, const std::string& text) {
  size_t leading = 0;
  if (text.find_first_of(",\n\r") != std::string::npos || trim(text, leading).size() != text.size())
    throw DatasetError(file.string(), 0, 0,
                       std::string(what) + " '" + text +
                           "' cannot be written to CSV: it must not contain commas, line breaks or surrounding spaces");
  return text;
}

std::string fixed(double value, int decimals) {
  char buffer[64];
  const int n = std::snprintf(buffer, sizeof buffer, "%.*f", decimals, value);
  return n > 0 && n < static_cast<int>(sizeof buffer) ? std::string(buffer, static_cast<size_t>(n)) : exact(value);
}

std::string exact(double value) {
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
  return std::string(buffer, result.ptr);
}

}  // namespace orthonav::dataset::csv
