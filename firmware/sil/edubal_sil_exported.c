/*
 * edubal_sil_exported.c - software in the loop for an exported controller (edubal firmware):
 * the entry point that hands the host the configuration compiled into the build
 * (edubal_config.c of the export), so the host can check it and run it.
 */
#include <string.h>

#include "../edubal_fw.h"
#include "edubal_config.h"

/* Copy the compiled-in configuration into *c; returns the firmware's check of it (0: runs). */
int32_t edubal_sil_exported_config(edubal_fw_config_t *c) {
  *c = edubal_exported_config;
  return edubal_fw_check_config(c);
}
