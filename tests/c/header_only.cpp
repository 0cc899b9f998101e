// The header compiles on its own as C++11 and C++17 with warnings as errors.
#include "tactile.h"
int main() { return tactile_version_number() > 0 ? 0 : 1; }
