/* The app the out-of-tree controller lives in: the app layer needs an appMain, which idles (as in
 * the firmware's app_out_of_tree_controller example). Select the controller with the stabilizer
 * parameter stabilizer.controller = 6 (ControllerTypeOot) or CONFIG_CONTROLLER_OOT's default. */
#include "FreeRTOS.h"
#include "app.h"
#include "task.h"

void appMain(void) {
    while (1) {
        vTaskDelay(M2T(2000));
    }
}
