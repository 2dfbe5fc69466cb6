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
  # Eigen stops trusting glibc's 16-byte malloc alignment under ASan (__SANITIZE_ADDRESS__) and
  # switches to its hand-made aligned allocator, whose blocks the uninstrumented Debian libraries
  # (PCL: clouds allocated in libpcl_*, freed in our code) do not use: an allocator mismatch ASan
  # reports as a heap overflow. Keep the libraries' ABI (x86_64 glibc malloc is 16-byte aligned,
  # and the build has no AVX, so EIGEN_MAX_ALIGN_BYTES is 16).
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()
