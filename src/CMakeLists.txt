# Libraries, one per concern. Dependencies point one way:
#   geo <- maps <- {sim, vision, tilefetch} ; geo <- estimation ; {estimation, vision} <- pipeline <- replay -> score ;
#   mavlink <- link <- fc <- service ; sim <- camera <- service ; {sim, link} <- autopilot_sim
foreach(module geo maps tilefetch dataset sim camera estimation vision pipeline score replay mavlink link fc api localize config service autopilot_sim)
  add_subdirectory(${module})
endforeach()
