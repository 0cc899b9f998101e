/* The header compiles on its own (C99, C11) with warnings as errors. */
#include "tactile.h"
int main(void) { return tactile_version_number() > 0 ? 0 : 1; }
