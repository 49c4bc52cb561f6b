# Libraries, one per concern. Dependencies point one way:
#   geo <- maps <- {sim, vision} ; geo <- estimation ; {estimation, vision} <- pipeline <- replay -> score ;
#   mavlink <- link <- fc <- service
foreach(module geo maps dataset sim estimation vision pipeline score replay mavlink link fc service)
  add_subdirectory(${module})
endforeach()
