function(vdbloc_set_warnings target)
  target_compile_options(${target} PRIVATE
    $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wno-deprecated-declarations -Wno-missing-field-initializers>)
endfunction()

if(VDBLOC_SANITIZE)
  set(_san "-fsanitize=${VDBLOC_SANITIZE}" -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_compile_options($<$<COMPILE_LANGUAGE:CXX>:${_san}> $<$<COMPILE_LANGUAGE:C>:${_san}>)
  add_link_options(-fsanitize=${VDBLOC_SANITIZE})
endif()
