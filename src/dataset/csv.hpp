// Internal to orthonav (dataset and score): a small strict CSV reader and the number formatting
// the writers share. Not part of the dataset contract.
//
// Format: first non-comment line is the header; columns are found by name, so their order is free;
// lines starting with '#' and blank lines are skipped; fields are separated by ',' with no quoting
// (so no field may contain a comma); spaces around fields are ignored.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace orthonav::dataset::csv {

class Reader {
 public:
  // Reads the whole file; throws DatasetError when it cannot be read or has no header row.
  explicit Reader(const std::filesystem::path& file);

  // -1 when the header has no such column.
  int column(std::string_view name) const;
  // Index of a column the file must have; throws DatasetError naming it otherwise.
  int required_column(std::string_view name) const;

  // Advances to the next data row; false at the end of the file.
  bool next_row();
  int line() const { return line_number_; }

  bool empty(int column) const;
  std::string_view text(int column) const;
  // A finite number filling the whole field; throws DatasetError at the field otherwise.
  double number(int column) const;
  // As number(), but an absent column or an empty field gives nullopt.
  std::optional<double> optional_number(int column) const;

  // Throws DatasetError pointing at the field of `column` in the current row (column -1: the line).
  [[noreturn]] void fail(int column, const std::string& problem) const;
  const std::string& file() const { return file_; }

 private:
  struct Field {
    std::string_view text;  // trimmed
    int char_column;        // 1-based, where the trimmed text starts
  };
  void split_current_line(std::string_view line);

  std::string file_;
  std::string content_;
  size_t cursor_ = 0;  // start of the next unread line in content_
  int line_number_ = 0;
  std::vector<std::string> header_;
  std::vector<Field> fields_;
};

// The text of a field to write; throws DatasetError for text the reader could not read back
// (a comma, a line break, or surrounding spaces).
const std::string& checked_text(const std::filesystem::path& file, std::string_view what, const std::string& text);

// Fixed decimals ("%.*f"), for columns with a known useful resolution (times, degrees, metres).
std::string fixed(double value, int decimals);
// Shortest text that reads back to exactly the same double.
std::string exact(double value);

}  // namespace orthonav::dataset::csv
