function(vdbloc_set_warnings target)
  target_compile_options(${target} PRIVATE
    $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wno-deprecated-declarations -Wno-missing-field-initializers -Werror=undef>)
endfunction()

# -DVDBLOC_SANITIZE=address,undefined instruments all host C/C++ code (CUDA device code is not
# instrumented; configure the sanitizer build with -DVDBLOC_CUDA=OFF).
if(VDBLOC_SANITIZE)
  foreach(flag -fsanitize=${VDBLOC_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
    add_compile_options($<$<COMPILE_LANGUAGE:CXX>:${flag}> $<$<COMPILE_LANGUAGE:C>:${flag}>)
  endforeach()
  add_link_options(-fsanitize=${VDBLOC_SANITIZE})
endif()
