/* Compiled into every native library (dynamics/native_build.py): the hash of the sources it was
 * built from, which the loader compares with the sources beside it. */
#ifndef MRS_SOURCE_HASH
#error "MRS_SOURCE_HASH is set by setup.py"
#endif
const char *mrs_source_hash(void) { return MRS_SOURCE_HASH; }
