/* startup_m4.s - the vector table of the processor-in-the-loop image (edubal_pil.c): initial
 * stack pointer, reset and the fault handlers. */
  .syntax unified
  .section .vectors, "a"
  .word __stack_top
  .word pil_reset
  .word pil_fault   /* NMI */
  .word pil_fault   /* hard fault */
  .word pil_fault   /* memory management */
  .word pil_fault   /* bus fault */
  .word pil_fault   /* usage fault */
