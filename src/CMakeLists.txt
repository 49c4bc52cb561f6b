# Libraries, one per concern. Dependencies point one way:
#   geo <- maps <- sim ; geo <- estimation ; dataset <- replay -> estimation, score
foreach(module geo maps dataset sim estimation score replay)
  add_subdirectory(${module})
endforeach()
